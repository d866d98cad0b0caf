#include "hal/i2cdev/i2c_device.hpp"

#include <fcntl.h>
#include <linux/i2c-dev.h>
#include <linux/i2c.h>
#include <sys/ioctl.h>

#include <algorithm>
#include <cstdio>
#include <cstring>

namespace hal {

using gfimu::throw_errno;

namespace {
std::string addr_hex(unsigned v) {
  char b[8];
  std::snprintf(b, sizeof b, "0x%02x", v);
  return b;
}

int smbus_access(int fd, char rw, std::uint8_t cmd, int size, i2c_smbus_data* data) {
  i2c_smbus_ioctl_data args;
  args.read_write = rw;
  args.command = cmd;
  args.size = size;
  args.data = data;
  return ::ioctl(fd, I2C_SMBUS, &args);
}
}  // namespace

I2cDevice::I2cDevice(const std::string& bus, std::uint16_t address)
    : name_(bus + "@" + addr_hex(address)), addr_(address) {
  fd_.reset(::open(bus.c_str(), O_RDWR | O_CLOEXEC));
  if (!fd_) throw_errno(bus + ": cannot open i2c-dev");
  unsigned long funcs = 0;
  if (::ioctl(fd_.get(), I2C_FUNCS, &funcs) < 0) throw_errno(name_ + ": I2C_FUNCS");
  plain_i2c_ = (funcs & I2C_FUNC_I2C) != 0;
  smbus_block_ = (funcs & I2C_FUNC_SMBUS_READ_I2C_BLOCK) != 0;
  if (!plain_i2c_) {
    if (!(funcs & I2C_FUNC_SMBUS_READ_BYTE_DATA) || !(funcs & I2C_FUNC_SMBUS_WRITE_BYTE_DATA)) {
      throw std::system_error(ENOTSUP, std::generic_category(),
                              name_ + ": adapter supports neither I2C transfers nor SMBus byte data");
    }
    if (::ioctl(fd_.get(), I2C_SLAVE, static_cast<unsigned long>(addr_)) < 0) throw_errno(name_ + ": I2C_SLAVE");
  }
}

void I2cDevice::transfer(std::span<const std::uint8_t> tx, std::span<std::uint8_t> rx) {
  if (!plain_i2c_) {
    throw std::system_error(ENOTSUP, std::generic_category(), name_ + ": raw transfers need an I2C-capable adapter");
  }
  i2c_msg msgs[2];
  int n = 0;
  if (!tx.empty()) {
    msgs[n].addr = addr_;
    msgs[n].flags = 0;
    msgs[n].len = static_cast<std::uint16_t>(tx.size());
    msgs[n].buf = const_cast<std::uint8_t*>(tx.data());
    ++n;
  }
  if (!rx.empty()) {
    msgs[n].addr = addr_;
    msgs[n].flags = I2C_M_RD;
    msgs[n].len = static_cast<std::uint16_t>(rx.size());
    msgs[n].buf = rx.data();
    ++n;
  }
  i2c_rdwr_ioctl_data data{msgs, static_cast<std::uint32_t>(n)};
  if (::ioctl(fd_.get(), I2C_RDWR, &data) < 0) throw_errno(name_ + ": I2C_RDWR");
}

void I2cDevice::read_registers(std::uint8_t reg, std::span<std::uint8_t> out) {
  if (plain_i2c_) {
    const std::uint8_t r = reg;
    i2c_msg msgs[2];
    msgs[0] = {addr_, 0, 1, const_cast<std::uint8_t*>(&r)};
    msgs[1] = {addr_, I2C_M_RD, static_cast<std::uint16_t>(out.size()), out.data()};
    i2c_rdwr_ioctl_data data{msgs, 2};
    if (::ioctl(fd_.get(), I2C_RDWR, &data) < 0) throw_errno(name_ + ": I2C_RDWR read of register " + addr_hex(reg));
    return;
  }
  size_t done = 0;
  while (done < out.size()) {
    const auto r = static_cast<std::uint8_t>(reg + done);
    i2c_smbus_data d;
    if (smbus_block_) {
      const size_t len = std::min<size_t>(I2C_SMBUS_BLOCK_MAX, out.size() - done);
      d.block[0] = static_cast<std::uint8_t>(len);
      if (smbus_access(fd_.get(), I2C_SMBUS_READ, r, I2C_SMBUS_I2C_BLOCK_DATA, &d) < 0) {
        throw_errno(name_ + ": SMBus block read of register " + addr_hex(r));
      }
      std::copy_n(d.block + 1, len, out.begin() + static_cast<std::ptrdiff_t>(done));
      done += len;
    } else {
      if (smbus_access(fd_.get(), I2C_SMBUS_READ, r, I2C_SMBUS_BYTE_DATA, &d) < 0) {
        throw_errno(name_ + ": SMBus read of register " + addr_hex(r));
      }
      out[done++] = d.byte;
    }
  }
}

void I2cDevice::write_register(std::uint8_t reg, std::uint8_t value) {
  if (plain_i2c_) {
    const std::uint8_t tx[2] = {reg, value};
    transfer(tx, {});
    return;
  }
  i2c_smbus_data d;
  d.byte = value;
  if (smbus_access(fd_.get(), I2C_SMBUS_WRITE, reg, I2C_SMBUS_BYTE_DATA, &d) < 0) {
    throw_errno(name_ + ": SMBus write of register " + addr_hex(reg));
  }
}

}  // namespace hal
