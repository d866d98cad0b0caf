#include "hal/spidev/spi_device.hpp"

#include <fcntl.h>
#include <linux/spi/spidev.h>
#include <sys/ioctl.h>

#include <algorithm>
#include <cstdio>
#include <cstring>

namespace hal {

using gfimu::throw_errno;

SpiDevice::SpiDevice(std::string path, SpiOptions opt) : path_(std::move(path)), opt_(opt) {
  fd_.reset(::open(path_.c_str(), O_RDWR | O_CLOEXEC));
  if (!fd_) throw_errno(path_ + ": cannot open spidev");
  std::uint8_t mode = opt_.mode;
  if (::ioctl(fd_.get(), SPI_IOC_WR_MODE, &mode) < 0) throw_errno(path_ + ": SPI_IOC_WR_MODE " + std::to_string(mode));
  std::uint8_t bits = opt_.bits;
  if (::ioctl(fd_.get(), SPI_IOC_WR_BITS_PER_WORD, &bits) < 0) {
    throw_errno(path_ + ": SPI_IOC_WR_BITS_PER_WORD " + std::to_string(bits));
  }
  std::uint32_t speed = opt_.speed_hz;
  if (::ioctl(fd_.get(), SPI_IOC_WR_MAX_SPEED_HZ, &speed) < 0) {
    throw_errno(path_ + ": SPI_IOC_WR_MAX_SPEED_HZ " + std::to_string(speed));
  }
  tx_.reserve(64);
  rx_.reserve(64);
}

void SpiDevice::message(const char* what) {
  spi_ioc_transfer xfer;
  std::memset(&xfer, 0, sizeof xfer);
  xfer.tx_buf = reinterpret_cast<std::uintptr_t>(tx_.data());
  xfer.rx_buf = reinterpret_cast<std::uintptr_t>(rx_.data());
  xfer.len = static_cast<std::uint32_t>(tx_.size());
  xfer.speed_hz = opt_.speed_hz;
  xfer.bits_per_word = opt_.bits;
  if (::ioctl(fd_.get(), SPI_IOC_MESSAGE(1), &xfer) < 0) throw_errno(path_ + ": SPI_IOC_MESSAGE " + what);
}

void SpiDevice::transfer(std::span<const std::uint8_t> tx, std::span<std::uint8_t> rx) {
  // One full-duplex message of max(tx, rx) bytes (spidev.rst, "Full duplex").
  const size_t n = std::max(tx.size(), rx.size());
  tx_.assign(n, 0);
  rx_.assign(n, 0);
  std::copy(tx.begin(), tx.end(), tx_.begin());
  message("transfer");
  std::copy_n(rx_.begin(), rx.size(), rx.begin());
}

void SpiDevice::read_registers(std::uint8_t reg, std::span<std::uint8_t> out) {
  // Command byte, then one dummy byte per register; data arrive after the command byte.
  tx_.assign(out.size() + 1, 0);
  rx_.assign(out.size() + 1, 0);
  tx_[0] = static_cast<std::uint8_t>((reg << opt_.reg_shift) | opt_.read_flag);
  char what[32];
  std::snprintf(what, sizeof what, "read of register 0x%02x", reg);
  message(what);
  std::copy(rx_.begin() + 1, rx_.end(), out.begin());
}

void SpiDevice::write_register(std::uint8_t reg, std::uint8_t value) {
  const std::uint8_t tx[2] = {static_cast<std::uint8_t>(reg << opt_.reg_shift), value};
  std::uint8_t rx[2] = {};
  transfer(tx, rx);
}

}  // namespace hal
