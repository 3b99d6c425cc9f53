#!/usr/bin/env python3
"""A small copy of a large PNG for the README: its top rows, scaled down by a
whole factor (box filter) and stored with a 256-colour palette. The demo's
contact sheet (navmap export --png) holds every key scene at full thumbnail
size, tens of megabytes for the building loop; the README shows its first
rows. Standard library only (zlib), so a fresh clone needs nothing more.

Usage: shrink_png.py IN OUT [--rows N] [--scale K]
  --rows N   keep the first N rows of IN (default: all)
  --scale K  average K x K pixels into one (default 2)
"""
import argparse
import struct
import sys
import zlib


def read_rows(path, keep):
    """(width, rows of RGB bytes): the first `keep` rows of an 8-bit RGB or RGBA PNG."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise SystemExit(f"{path}: not a PNG")
    pos, idat = 8, []
    width = height = channels = None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or colour not in (2, 6) or interlace:
                raise SystemExit(f"{path}: only 8-bit RGB/RGBA, non-interlaced PNGs are read")
            channels = 3 if colour == 2 else 4
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    keep = height if keep is None else min(keep, height)
    stride = width * channels
    inflate = zlib.decompressobj()
    stream = b""
    chunks = iter(idat)
    prev = bytearray(stride)
    rows = []
    while len(rows) < keep:
        while len(stream) < stride + 1:
            stream += inflate.decompress(next(chunks))
        kind, line = stream[0], bytearray(stream[1:stride + 1])
        stream = stream[stride + 1:]
        unfilter(kind, line, prev, channels)
        rows.append(line if channels == 3 else bytearray(b for i, b in enumerate(line) if i % 4 != 3))
        prev = line
    return width, rows


def unfilter(kind, line, prev, bpp):
    n = len(line)
    if kind == 1:
        for i in range(bpp, n):
            line[i] = (line[i] + line[i - bpp]) & 255
    elif kind == 2:
        for i in range(n):
            line[i] = (line[i] + prev[i]) & 255
    elif kind == 3:
        for i in range(n):
            left = line[i - bpp] if i >= bpp else 0
            line[i] = (line[i] + ((left + prev[i]) >> 1)) & 255
    elif kind == 4:
        for i in range(n):
            a = line[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255


def scale_down(width, rows, k):
    """Box filter: each k x k block of pixels becomes their mean."""
    w = width // k
    out = []
    for y in range(0, len(rows) - k + 1, k):
        block = rows[y:y + k]
        line = bytearray(3 * w)
        for x in range(w):
            for c in range(3):
                s = 0
                for r in block:
                    base = 3 * x * k + c
                    s += sum(r[base + 3 * j] for j in range(k))
                line[3 * x + c] = s // (k * k)
        out.append(line)
    return w, out


def palette_of(rows):
    """256 colours: the most frequent at 5 bits a channel, each pixel mapped to the nearest."""
    counts = {}
    for r in rows:
        for i in range(0, len(r), 3):
            key = (r[i] >> 3) << 10 | (r[i + 1] >> 3) << 5 | r[i + 2] >> 3
            counts[key] = counts.get(key, 0) + 1
    chosen = sorted(counts, key=counts.get, reverse=True)[:256]
    colours = [((k >> 10) << 3 | 4, ((k >> 5) & 31) << 3 | 4, (k & 31) << 3 | 4) for k in chosen]
    nearest = {}
    for k in counts:
        rgb = ((k >> 10) << 3 | 4, ((k >> 5) & 31) << 3 | 4, (k & 31) << 3 | 4)
        nearest[k] = min(range(len(colours)),
                         key=lambda j: sum((a - b) ** 2 for a, b in zip(rgb, colours[j])))
    return colours, nearest


def write_indexed(path, width, rows, colours, nearest):
    raw = bytearray()
    for r in rows:
        raw.append(0)
        for i in range(0, len(r), 3):
            raw.append(nearest[(r[i] >> 3) << 10 | (r[i + 1] >> 3) << 5 | r[i + 2] >> 3])

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    plte = b"".join(bytes(c) for c in colours)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", width, len(rows), 8, 3, 0, 0, 0)))
        f.write(chunk(b"PLTE", plte))
        f.write(chunk(b"IDAT", zlib.compress(bytes(raw), 9)))
        f.write(chunk(b"IEND", b""))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--rows", type=int, default=None)
    ap.add_argument("--scale", type=int, default=2)
    a = ap.parse_args()
    width, rows = read_rows(a.input, a.rows)
    if a.scale > 1:
        width, rows = scale_down(width, rows, a.scale)
    colours, nearest = palette_of(rows)
    write_indexed(a.output, width, rows, colours, nearest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
