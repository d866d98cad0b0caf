"""A PNG reader for the tests (standard library: zlib), 8-bit RGB or RGBA only.

read_png checks the signature, every chunk's CRC and the size of the image data;
decode_png also undoes the row filters (PNG spec, section 9), for pixel checks.
"""

import zlib

from e2e import Fail, check


def read_png(data):
    """(width, height, channels, raw) of a PNG: raw is the decompressed, still filtered
    image data, checked to be height rows of 1 + width x channels bytes."""
    check(data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG (signature %r)" % data[:8])
    pos, idat, ihdr, end = 8, [], None, False
    while pos + 12 <= len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        check(zlib.crc32(kind + body) == int.from_bytes(data[pos + 8 + n:pos + 12 + n], "big"),
              "PNG chunk %r: bad CRC" % kind)
        if kind == b"IHDR":
            ihdr = body
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            end = True
            break
        pos += 12 + n
    check(ihdr is not None and end, "PNG without IHDR or IEND (cut short?)")
    w, h = int.from_bytes(ihdr[0:4], "big"), int.from_bytes(ihdr[4:8], "big")
    depth, ctype, interlace = ihdr[8], ihdr[9], ihdr[12]
    check(depth == 8 and ctype in (2, 6) and interlace == 0,
          "PNG depth %d colour type %d interlace %d: want 8-bit RGB(A), not interlaced" % (depth, ctype, interlace))
    ch = 3 if ctype == 2 else 4
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        raise Fail("PNG image data: %s" % e) from None
    check(len(raw) == h * (w * ch + 1), "PNG data: %d bytes for %dx%d" % (len(raw), w, h))
    return w, h, ch, raw


def decode_png(data):
    """(width, height, channels, rows) of an 8-bit RGB or RGBA PNG, rows unfiltered."""
    w, h, ch, raw = read_png(data)
    stride = w * ch
    rows, prev = [], bytes(stride)
    for y in range(h):
        f = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        if f == 1:  # Sub
            for i in range(ch, stride):
                line[i] = (line[i] + line[i - ch]) & 255
        elif f == 2:  # Up
            line = bytearray((a + b) & 255 for a, b in zip(line, prev))
        elif f == 3:  # Average
            for i in range(stride):
                left = line[i - ch] if i >= ch else 0
                line[i] = (line[i] + ((left + prev[i]) >> 1)) & 255
        elif f == 4:  # Paeth
            for i in range(stride):
                a = line[i - ch] if i >= ch else 0
                b = prev[i]
                c = prev[i - ch] if i >= ch else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        else:
            check(f == 0, "PNG row %d: filter %d" % (y, f))
        rows.append(bytes(line))
        prev = rows[-1]
    return w, h, ch, rows
