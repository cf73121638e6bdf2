#!/usr/bin/env python3
"""Adds trajrobust's checksum to safetensors files trajrobust wrote before it had one.

Usage: tools/add_weights_checksum.py FILE...

The result is byte for byte what trajrobust's own writer gives for the same
tensors and metadata (include/trajrobust/safetensors.h): "trajrobust_crc32" last
in __metadata__, the header padded with spaces to a multiple of 8, and the CRC-32
(zlib's) of the whole file with those 8 hex digits read as "00000000".
Each file is replaced through a temporary file and a rename.
"""
import json
import os
import struct
import sys
import zlib

KEY = '"trajrobust_crc32":"'


def add_checksum(path):
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = data[8:8 + n].decode("utf-8").rstrip(" ")
    body = data[8 + n:]
    meta = json.loads(header).get("__metadata__")
    if meta is None or "trajrobust_crc32" in meta:
        return f"{path}: {'already has a checksum' if meta else 'no __metadata__, left alone'}"
    start = header.index('"__metadata__":{')
    # Metadata values are strings, in which an unescaped '"' cannot occur, so the
    # first '},"' after the start closes the metadata object.
    end = header.index('},"', start)
    header = header[:end] + "," + KEY + "00000000" + '"' + header[end:]
    header += " " * (-len(header) % 8)
    content = bytearray(struct.pack("<Q", len(header)) + header.encode("utf-8") + body)
    at = 8 + header.index(KEY) + len(KEY)
    content[at:at + 8] = b"%08x" % zlib.crc32(bytes(content))
    tmp = path + ".tmp.%d" % os.getpid()
    with open(tmp, "wb") as f:
        f.write(content)
    os.replace(tmp, path)
    return f"{path}: checksum added"


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for p in sys.argv[1:]:
        print(add_checksum(p))
