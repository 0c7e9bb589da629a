"""The escapes of firmware/protocol/vectors.txt (\\\\ and \\xHH), shared by the vector tests."""
from __future__ import annotations


def unescape(text: str) -> bytes:
    out, i = bytearray(), 0
    while i < len(text):
        if text.startswith("\\\\", i):
            out += b"\\"
            i += 2
        elif text.startswith("\\x", i):
            out.append(int(text[i + 2:i + 4], 16))
            i += 4
        else:
            out += text[i].encode()
            i += 1
    return bytes(out)
