#!/usr/bin/env python3
"""Decode a captured MAVLink byte stream with pymavlink and check it against expectations.

usage: decode_mavlink.py CAPTURE.bin EXPECTED.json

EXPECTED.json is a list of {"type": NAME, "srcSystem": n, "srcComponent": n, "fields": {...}}
in the order the messages must appear (other messages in between are allowed). Floats compare
at float32 precision; NaN matches NaN; lists compare element-wise; strings exactly.
Exit status 0 when every expected message was found with every field equal, 1 otherwise.
"""
import json
import math
import sys

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


def same(a, b):
    if isinstance(b, list):
        return isinstance(a, (list, tuple)) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(b, str):
        if isinstance(a, bytes):
            a = a.decode("utf-8", "replace")
        return a.rstrip("\x00") == b
    if b is None:  # JSON cannot carry NaN portably: null means NaN
        return isinstance(a, float) and math.isnan(a)
    if isinstance(b, float) or isinstance(a, float):
        if math.isnan(a) and math.isnan(b):
            return True
        return abs(a - b) <= 1e-6 * max(1.0, abs(b))
    return a == b


def main():
    capture, expected = sys.argv[1], sys.argv[2]
    data = open(capture, "rb").read()
    want = json.load(open(expected))
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    msgs = []
    for i in range(0, len(data), 512):
        msgs += [m for m in parser.parse_buffer(data[i:i + 512]) or []]
    bad = [m for m in msgs if m.get_type() == "BAD_DATA"]
    if bad:
        print(f"{len(bad)} frames pymavlink could not decode (bad CRC or unknown id)")
        return 1
    if any(m.get_header().mlen is not None and not (m.get_msgbuf()[0] == 0xFD) for m in msgs):
        print("a frame is not MAVLink 2")
        return 1
    print(f"pymavlink decoded {len(msgs)} messages: " + ", ".join(sorted({m.get_type() for m in msgs})))
    at = 0
    failures = 0
    for w in want:
        while at < len(msgs) and msgs[at].get_type() != w["type"]:
            at += 1
        if at == len(msgs):
            print(f"missing {w['type']} (expected in this order: {[x['type'] for x in want]})")
            return 1
        m = msgs[at]
        at += 1
        if m.get_srcSystem() != w["srcSystem"] or m.get_srcComponent() != w["srcComponent"]:
            print(f"{w['type']}: from {m.get_srcSystem()}/{m.get_srcComponent()}, want {w['srcSystem']}/{w['srcComponent']}")
            failures += 1
        for k, v in w["fields"].items():
            got = getattr(m, k)
            if not same(got, v):
                print(f"{w['type']}.{k}: pymavlink reads {got!r}, bridge meant {v!r}")
                failures += 1
    print(f"checked {len(want)} messages field by field: {failures} mismatches")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
