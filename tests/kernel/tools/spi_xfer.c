/* spi_xfer: one full-duplex spidev transfer, for the kernel test tier.
 *
 *   spi_xfer [-s HZ] [-m MODE] DEV BYTE...   sends the hex BYTEs in one
 *                                            SPI_IOC_MESSAGE, prints the
 *                                            received bytes as hex
 *   spi_xfer [-s HZ] [-m MODE] DEV r REG N   ADXL355-style read: sends
 *                                            (REG << 1) | 1 and N dummy bytes,
 *                                            prints the N bytes read
 *   spi_xfer [-s HZ] [-m MODE] DEV w REG V.. ADXL355-style write: sends
 *                                            REG << 1, then the bytes V..
 *   -2  sends the command byte (the first) as its own transfer and the rest
 *       as a second one without a tx buffer, in one SPI_IOC_MESSAGE(2): the
 *       usual "address, then read" pattern of register drivers
 * Output: space-separated two-digit lowercase hex, one line.
 * Exit status: 0 ok, 1 ioctl/open error (message names the device), 2 usage.
 */
#include <errno.h>
#include <fcntl.h>
#include <linux/spi/spidev.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <unistd.h>

static int usage(void)
{
	fprintf(stderr, "usage: spi_xfer [-2] [-s HZ] [-m MODE] DEV (BYTE...|r REG N|w REG V...)\n");
	return 2;
}

static int parse_byte(const char *s, uint8_t *out)
{
	char *end;
	unsigned long v = strtoul(s, &end, 16);

	if (*s == 0 || *end != 0 || v > 0xff)
		return -1;
	*out = (uint8_t)v;
	return 0;
}

int main(int argc, char **argv)
{
	uint32_t speed = 1000000;
	uint8_t mode = SPI_MODE_0, bits = 8;
	uint8_t tx[4096], rx[4096];
	size_t n = 0, skip = 0;
	int opt, fd, i, split = 0;

	while ((opt = getopt(argc, argv, "s:m:2")) != -1) {
		if (opt == '2')
			split = 1;
		else if (opt == 's')
			speed = strtoul(optarg, NULL, 0);
		else if (opt == 'm')
			mode = (uint8_t)strtoul(optarg, NULL, 0);
		else
			return usage();
	}
	if (argc - optind < 2)
		return usage();
	const char *dev = argv[optind++];

	if (strcmp(argv[optind], "r") == 0) {
		uint8_t reg;
		long cnt;

		if (argc - optind != 3 || parse_byte(argv[optind + 1], &reg))
			return usage();
		cnt = strtol(argv[optind + 2], NULL, 0);
		if (cnt < 1 || cnt > (long)sizeof(tx) - 1)
			return usage();
		tx[0] = (uint8_t)(reg << 1 | 1);
		memset(tx + 1, 0, cnt);
		n = cnt + 1;
		skip = 1;
	} else if (strcmp(argv[optind], "w") == 0) {
		uint8_t reg;

		if (argc - optind < 3 || parse_byte(argv[optind + 1], &reg))
			return usage();
		tx[n++] = (uint8_t)(reg << 1);
		for (i = optind + 2; i < argc; i++)
			if (n >= sizeof(tx) || parse_byte(argv[i], &tx[n++]))
				return usage();
		skip = n;  /* nothing meaningful comes back */
	} else {
		for (i = optind; i < argc; i++)
			if (n >= sizeof(tx) || parse_byte(argv[i], &tx[n++]))
				return usage();
	}

	fd = open(dev, O_RDWR);
	if (fd < 0) {
		fprintf(stderr, "spi_xfer: %s: %s\n", dev, strerror(errno));
		return 1;
	}
	if (ioctl(fd, SPI_IOC_WR_MODE, &mode) < 0 ||
	    ioctl(fd, SPI_IOC_WR_BITS_PER_WORD, &bits) < 0 ||
	    ioctl(fd, SPI_IOC_WR_MAX_SPEED_HZ, &speed) < 0) {
		fprintf(stderr, "spi_xfer: %s: setup: %s\n", dev, strerror(errno));
		return 1;
	}
	struct spi_ioc_transfer xfer[2];
	int nx = (split && n > 1) ? 2 : 1;

	memset(xfer, 0, sizeof(xfer));
	memset(rx, 0, sizeof(rx));
	xfer[0].tx_buf = (uintptr_t)tx;
	xfer[0].rx_buf = (uintptr_t)rx;
	xfer[0].len = nx == 2 ? 1 : (uint32_t)n;
	if (nx == 2) {
		xfer[1].rx_buf = (uintptr_t)(rx + 1);  /* no tx_buf: zeros are sent */
		xfer[1].len = (uint32_t)n - 1;
	}
	for (i = 0; i < nx; i++) {
		xfer[i].speed_hz = speed;
		xfer[i].bits_per_word = bits;
	}
	if (ioctl(fd, SPI_IOC_MESSAGE(nx), xfer) < 0) {
		fprintf(stderr, "spi_xfer: %s: SPI_IOC_MESSAGE(%d): %s\n", dev, nx, strerror(errno));
		return 1;
	}
	close(fd);
	for (size_t j = skip; j < n; j++)
		printf("%s%02x", j == skip ? "" : " ", rx[j]);
	printf("\n");
	return 0;
}
