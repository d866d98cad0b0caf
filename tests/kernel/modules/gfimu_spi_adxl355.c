// SPDX-License-Identifier: GPL-2.0
/*
 * gfimu_spi_adxl355: a software SPI controller with four chip selects, each
 * wired to an emulated ADXL355 accelerometer.  Used by the gfimu kernel test
 * tier (tests/kernel) inside a QEMU guest, where x86 has no SPI controller.
 *
 * Every chip select carries an spi_device with modalias "dh2228fv", which the
 * stock spidev driver binds to, so /dev/spidevB.0 .. /dev/spidevB.3 appear and
 * user space talks to the emulated chips through the real spidev path.
 *
 * Protocol (ADXL355 datasheet, SPI): the first byte of a message (chip select
 * asserted) is the command, (reg << 1) | 1 = read, (reg << 1) = write; the
 * following bytes are read from / written to reg, reg+1, ... (auto-increment),
 * except FIFO_DATA (0x11), which does not increment and streams the FIFO.
 * A transfer with cs_change set ends the command inside a message.
 *
 * Sample data is deterministic (see tests/kernel/README.md):
 *   raw(c, a, k) = wrap20(s_a * ((3*c + a + 1) * 1000 + 7*k)),
 *   a = 0,1,2 for X,Y,Z;  s_X = s_Z = +1, s_Y = -1;
 *   wrap20(v) wraps v into the signed 20-bit range [-2^19, 2^19).
 * k is the per-chip sample counter: it advances by one when a read whose
 * start register is XDATA3 (0x08) completes, and on every third FIFO entry
 * (Z) read from FIFO_DATA.
 *
 * debugfs (/sys/kernel/debug/gfimu_spi_adxl355/csN/):
 *   k      read/write the sample counter
 *   raw    write "X Y Z" (decimal raw 20-bit values) to freeze the data at
 *          those values, write "auto" to return to the formula; read shows
 *          the current mode and values
 *   poke   write "REG VALUE" (hex or decimal) to force a register's stored
 *          value (e.g. a wrong DEVID), including the read-only ID registers
 *   stats  read: messages, data reads, resets
 */
#include <linux/debugfs.h>
#include <linux/kernel.h>
#include <linux/module.h>
#include <linux/mutex.h>
#include <linux/platform_device.h>
#include <linux/slab.h>
#include <linux/spi/spi.h>
#include <linux/uaccess.h>

#define DRV_NAME "gfimu_spi_adxl355"
#define NCHIPS 4

/* ADXL355 register map */
#define REG_DEVID_AD 0x00
#define REG_DEVID_MST 0x01
#define REG_PARTID 0x02
#define REG_REVID 0x03
#define REG_STATUS 0x04
#define REG_FIFO_ENTRIES 0x05
#define REG_TEMP2 0x06
#define REG_TEMP1 0x07
#define REG_XDATA3 0x08
#define REG_ZDATA1 0x10
#define REG_FIFO_DATA 0x11
#define REG_OFFSET_X_H 0x1E
#define REG_ACT_COUNT 0x27
#define REG_FILTER 0x28
#define REG_FIFO_SAMPLES 0x29
#define REG_INT_MAP 0x2A
#define REG_SYNC 0x2B
#define REG_RANGE 0x2C
#define REG_POWER_CTL 0x2D
#define REG_SELF_TEST 0x2E
#define REG_RESET 0x2F
#define RESET_CODE 0x52

static int bus_num = -1;
module_param(bus_num, int, 0444);
MODULE_PARM_DESC(bus_num, "SPI bus number (-1 = dynamic)");

static unsigned int fifo_level = 4;
module_param(fifo_level, uint, 0644);
MODULE_PARM_DESC(fifo_level, "samples the FIFO holds in each batch (1..32)");

static char *modalias = "dh2228fv";
module_param(modalias, charp, 0444);
MODULE_PARM_DESC(modalias, "modalias of the spi devices (spidev binds dh2228fv)");

struct adxl_chip {
	struct mutex lock;
	int cs;
	u8 regs[256];
	u64 k;            /* sample counter */
	bool frozen;      /* raw values fixed through debugfs */
	s32 fixed[3];
	unsigned int fifo_left;  /* FIFO entries left in the current batch */
	unsigned int fifo_axis;  /* next FIFO entry axis: 0 X, 1 Y, 2 Z */
	u64 n_msgs, n_data_reads, n_resets;
	struct dentry *dir;
};

struct adxl_bus {
	struct platform_device *pdev;
	struct spi_controller *ctlr;
	struct adxl_chip chip[NCHIPS];
	struct spi_device *spi[NCHIPS];
	struct dentry *dbg;
};

static struct adxl_bus *the_bus;

static s32 wrap20(s64 v)
{
	s64 m = v + (1 << 19);

	m %= (1 << 20);
	if (m < 0)
		m += (1 << 20);
	return (s32)(m - (1 << 19));
}

static s32 chip_raw(struct adxl_chip *c, int axis)
{
	s64 base;

	if (c->frozen)
		return c->fixed[axis];
	base = (s64)(3 * c->cs + axis + 1) * 1000 + 7 * (s64)c->k;
	return wrap20(axis == 1 ? -base : base);
}

static void chip_reset(struct adxl_chip *c)
{
	memset(c->regs, 0, sizeof(c->regs));
	c->regs[REG_DEVID_AD] = 0xAD;
	c->regs[REG_DEVID_MST] = 0x1D;
	c->regs[REG_PARTID] = 0xED;
	c->regs[REG_REVID] = 0x01;
	c->regs[REG_FIFO_SAMPLES] = 0x60;
	c->regs[REG_RANGE] = 0x81;
	c->regs[REG_POWER_CTL] = 0x01;
	c->fifo_left = 0;
	c->fifo_axis = 0;
}

/* byte i (0..2) of the left-justified 20-bit value */
static u8 raw_byte(s32 raw, int i)
{
	u32 u = (u32)raw & 0xFFFFF;

	switch (i) {
	case 0:
		return (u >> 12) & 0xFF;
	case 1:
		return (u >> 4) & 0xFF;
	default:
		return (u & 0xF) << 4;
	}
}

static u8 fifo_entries(struct adxl_chip *c)
{
	if (c->fifo_left == 0) {
		unsigned int lvl = clamp(fifo_level, 1u, 32u);

		c->fifo_left = 3 * lvl;
		c->fifo_axis = 0;
	}
	return c->fifo_left;
}

static u8 chip_read(struct adxl_chip *c, u8 reg, unsigned int fifo_byte)
{
	switch (reg) {
	case REG_STATUS:
		/* DATA_RDY whenever measuring (POWER_CTL.STANDBY = 0) */
		return (c->regs[REG_POWER_CTL] & 1) ? 0 : 0x01;
	case REG_FIFO_ENTRIES:
		return fifo_entries(c);
	case REG_TEMP2:
		return 0x07;  /* 1885 LSB = 25 degC nominal */
	case REG_TEMP1:
		return 0x5D;
	case REG_XDATA3 ... REG_ZDATA1: {
		int off = reg - REG_XDATA3;

		return raw_byte(chip_raw(c, off / 3), off % 3);
	}
	case REG_FIFO_DATA: {
		int i = fifo_byte % 3;
		u8 v;

		if (c->fifo_left == 0)
			return i == 2 ? 0x02 : 0x00;  /* empty indicator */
		v = raw_byte(chip_raw(c, c->fifo_axis), i);
		if (i == 2) {
			if (c->fifo_axis == 0)
				v |= 0x01;  /* X-axis marker */
			c->fifo_left--;
			if (++c->fifo_axis == 3) {
				c->fifo_axis = 0;
				c->k++;
			}
		}
		return v;
	}
	case REG_RESET:
		return 0;
	default:
		return c->regs[reg];
	}
}

static void chip_write(struct adxl_chip *c, u8 reg, u8 val)
{
	if (reg == REG_RESET) {
		if (val == RESET_CODE) {
			chip_reset(c);
			c->n_resets++;
		}
		return;
	}
	if (reg <= REG_FIFO_DATA)
		return;  /* read-only */
	c->regs[reg] = val;
}

/* one chip-select-asserted command */
struct cmd_state {
	unsigned int pos;  /* bytes seen since CS asserted */
	bool read;
	u8 start, reg;
};

static void cmd_end(struct adxl_chip *c, struct cmd_state *st)
{
	if (st->pos > 1 && st->read && st->start == REG_XDATA3) {
		c->k++;
		c->n_data_reads++;
	}
	st->pos = 0;
}

static u8 cmd_byte(struct adxl_chip *c, struct cmd_state *st, u8 tx)
{
	u8 rx = 0;

	if (st->pos == 0) {
		st->read = tx & 1;
		st->start = st->reg = tx >> 1;
	} else if (st->read) {
		rx = chip_read(c, st->reg, st->pos - 1);
		if (st->reg != REG_FIFO_DATA)
			st->reg++;
	} else {
		chip_write(c, st->reg, tx);
		st->reg++;
	}
	st->pos++;
	return rx;
}

static int adxl_transfer_one_message(struct spi_controller *ctlr,
				     struct spi_message *msg)
{
	struct adxl_bus *bus = spi_controller_get_devdata(ctlr);
	struct spi_device *spi = msg->spi;
	struct adxl_chip *c;
	struct spi_transfer *xfer;
	struct cmd_state st = { 0 };
	int status = 0;

	if (spi->chip_select >= NCHIPS) {
		status = -EINVAL;
		goto out;
	}
	c = &bus->chip[spi->chip_select];
	mutex_lock(&c->lock);
	c->n_msgs++;
	list_for_each_entry(xfer, &msg->transfers, transfer_list) {
		const u8 *tx = xfer->tx_buf;
		u8 *rx = xfer->rx_buf;
		unsigned int i;

		if (xfer->bits_per_word && xfer->bits_per_word != 8) {
			status = -EINVAL;
			break;
		}
		for (i = 0; i < xfer->len; i++) {
			u8 r = cmd_byte(c, &st, tx ? tx[i] : 0);

			if (rx)
				rx[i] = r;
		}
		msg->actual_length += xfer->len;
		spi_transfer_delay_exec(xfer);
		if (xfer->cs_change && !list_is_last(&xfer->transfer_list, &msg->transfers))
			cmd_end(c, &st);
	}
	cmd_end(c, &st);
	mutex_unlock(&c->lock);
out:
	msg->status = status;
	spi_finalize_current_message(ctlr);
	return status;
}

/* ---- debugfs ---- */

static ssize_t dbg_write_common(struct file *f, const char __user *ubuf,
				size_t len, char *buf, size_t bufsz)
{
	if (len >= bufsz)
		return -EINVAL;
	if (copy_from_user(buf, ubuf, len))
		return -EFAULT;
	buf[len] = 0;
	return len;
}

static ssize_t k_read(struct file *f, char __user *ubuf, size_t len, loff_t *ppos)
{
	struct adxl_chip *c = f->private_data;
	char buf[32];
	int n;

	mutex_lock(&c->lock);
	n = scnprintf(buf, sizeof(buf), "%llu\n", c->k);
	mutex_unlock(&c->lock);
	return simple_read_from_buffer(ubuf, len, ppos, buf, n);
}

static ssize_t k_write(struct file *f, const char __user *ubuf, size_t len, loff_t *ppos)
{
	struct adxl_chip *c = f->private_data;
	char buf[32];
	u64 v;
	ssize_t r = dbg_write_common(f, ubuf, len, buf, sizeof(buf));

	if (r < 0)
		return r;
	if (kstrtou64(strim(buf), 0, &v))
		return -EINVAL;
	mutex_lock(&c->lock);
	c->k = v;
	mutex_unlock(&c->lock);
	return len;
}

static ssize_t raw_read(struct file *f, char __user *ubuf, size_t len, loff_t *ppos)
{
	struct adxl_chip *c = f->private_data;
	char buf[96];
	int n;

	mutex_lock(&c->lock);
	n = scnprintf(buf, sizeof(buf), "%s %d %d %d\n", c->frozen ? "fixed" : "auto",
		      chip_raw(c, 0), chip_raw(c, 1), chip_raw(c, 2));
	mutex_unlock(&c->lock);
	return simple_read_from_buffer(ubuf, len, ppos, buf, n);
}

static ssize_t raw_write(struct file *f, const char __user *ubuf, size_t len, loff_t *ppos)
{
	struct adxl_chip *c = f->private_data;
	char buf[96];
	int x, y, z;
	ssize_t r = dbg_write_common(f, ubuf, len, buf, sizeof(buf));

	if (r < 0)
		return r;
	mutex_lock(&c->lock);
	if (sysfs_streq(buf, "auto")) {
		c->frozen = false;
	} else if (sscanf(buf, "%d %d %d", &x, &y, &z) == 3) {
		c->fixed[0] = wrap20(x);
		c->fixed[1] = wrap20(y);
		c->fixed[2] = wrap20(z);
		c->frozen = true;
	} else {
		len = -EINVAL;
	}
	mutex_unlock(&c->lock);
	return len;
}

static ssize_t poke_write(struct file *f, const char __user *ubuf, size_t len, loff_t *ppos)
{
	struct adxl_chip *c = f->private_data;
	char buf[64];
	unsigned int reg, val;
	ssize_t r = dbg_write_common(f, ubuf, len, buf, sizeof(buf));

	if (r < 0)
		return r;
	if (sscanf(buf, "%i %i", &reg, &val) != 2 || reg > 0xFF || val > 0xFF)
		return -EINVAL;
	mutex_lock(&c->lock);
	c->regs[reg] = val;
	mutex_unlock(&c->lock);
	return len;
}

static ssize_t stats_read(struct file *f, char __user *ubuf, size_t len, loff_t *ppos)
{
	struct adxl_chip *c = f->private_data;
	char buf[128];
	int n;

	mutex_lock(&c->lock);
	n = scnprintf(buf, sizeof(buf), "messages %llu\ndata_reads %llu\nresets %llu\n",
		      c->n_msgs, c->n_data_reads, c->n_resets);
	mutex_unlock(&c->lock);
	return simple_read_from_buffer(ubuf, len, ppos, buf, n);
}

static const struct file_operations k_fops = {
	.owner = THIS_MODULE, .open = simple_open, .read = k_read, .write = k_write,
	.llseek = default_llseek,
};
static const struct file_operations raw_fops = {
	.owner = THIS_MODULE, .open = simple_open, .read = raw_read, .write = raw_write,
	.llseek = default_llseek,
};
static const struct file_operations poke_fops = {
	.owner = THIS_MODULE, .open = simple_open, .write = poke_write,
	.llseek = default_llseek,
};
static const struct file_operations stats_fops = {
	.owner = THIS_MODULE, .open = simple_open, .read = stats_read,
	.llseek = default_llseek,
};

static void adxl_debugfs_init(struct adxl_bus *bus)
{
	int i;

	bus->dbg = debugfs_create_dir(DRV_NAME, NULL);
	for (i = 0; i < NCHIPS; i++) {
		struct adxl_chip *c = &bus->chip[i];
		char name[8];

		snprintf(name, sizeof(name), "cs%d", i);
		c->dir = debugfs_create_dir(name, bus->dbg);
		debugfs_create_file("k", 0644, c->dir, c, &k_fops);
		debugfs_create_file("raw", 0644, c->dir, c, &raw_fops);
		debugfs_create_file("poke", 0200, c->dir, c, &poke_fops);
		debugfs_create_file("stats", 0444, c->dir, c, &stats_fops);
	}
}

/* ---- module ---- */

static int __init adxl_init(void)
{
	struct adxl_bus *bus;
	struct spi_controller *ctlr;
	int i, ret;

	bus = kzalloc(sizeof(*bus), GFP_KERNEL);
	if (!bus)
		return -ENOMEM;
	for (i = 0; i < NCHIPS; i++) {
		mutex_init(&bus->chip[i].lock);
		bus->chip[i].cs = i;
		chip_reset(&bus->chip[i]);
	}

	bus->pdev = platform_device_register_simple(DRV_NAME, -1, NULL, 0);
	if (IS_ERR(bus->pdev)) {
		ret = PTR_ERR(bus->pdev);
		goto err_free;
	}

	ctlr = spi_alloc_master(&bus->pdev->dev, 0);
	if (!ctlr) {
		ret = -ENOMEM;
		goto err_pdev;
	}
	spi_controller_set_devdata(ctlr, bus);
	ctlr->bus_num = bus_num;
	ctlr->num_chipselect = NCHIPS;
	ctlr->mode_bits = SPI_CPOL | SPI_CPHA | SPI_CS_HIGH | SPI_LSB_FIRST;
	ctlr->bits_per_word_mask = SPI_BPW_MASK(8);
	ctlr->max_speed_hz = 10000000;
	ctlr->min_speed_hz = 1000;
	ctlr->transfer_one_message = adxl_transfer_one_message;
	bus->ctlr = ctlr;

	ret = spi_register_controller(ctlr);
	if (ret) {
		spi_controller_put(ctlr);
		goto err_pdev;
	}

	for (i = 0; i < NCHIPS; i++) {
		struct spi_board_info bi = {
			.max_speed_hz = 10000000,
			.bus_num = ctlr->bus_num,
			.chip_select = i,
			.mode = SPI_MODE_0,
		};

		strscpy(bi.modalias, modalias, sizeof(bi.modalias));
		bus->spi[i] = spi_new_device(ctlr, &bi);
		if (!bus->spi[i]) {
			ret = -ENODEV;
			goto err_ctlr;
		}
	}

	adxl_debugfs_init(bus);
	the_bus = bus;
	dev_info(&ctlr->dev, "emulated ADXL355 x%d on spi bus %d (modalias %s)\n",
		 NCHIPS, ctlr->bus_num, modalias);
	return 0;

err_ctlr:
	spi_unregister_controller(ctlr);
err_pdev:
	platform_device_unregister(bus->pdev);
err_free:
	kfree(bus);
	return ret;
}

static void __exit adxl_exit(void)
{
	struct adxl_bus *bus = the_bus;

	debugfs_remove_recursive(bus->dbg);
	spi_unregister_controller(bus->ctlr);
	platform_device_unregister(bus->pdev);
	kfree(bus);
}

module_init(adxl_init);
module_exit(adxl_exit);
MODULE_DESCRIPTION("SPI controller with emulated ADXL355 chips for gfimu tests");
MODULE_LICENSE("GPL");
