"""The wire contract as data: every message's layout, generated from the codec's own tables.

``python -m bus.schema`` prints the JSON document checked in as ``docs/wire_schema.json`` (a test
keeps the two equal): header, trailer (CRC-32), enums, the key expressions, and per message its
type, version, byte offsets, types, units and which special float values each field admits. A
controller in any language can be written from it alone (``examples/wire_controller.py`` is one
that imports nothing from this repository). Any change of a layout changes this document and
the golden bytes of ``tests/data/wire_golden/``; the codec's ``VERSION`` of that message must go
up with it (tests/test_wire_contract.py).
"""

from __future__ import annotations

import json
import sys
from typing import Any

from bus.codec import (
    _LAYOUTS,
    _TRUTH_FIELDS,
    FLAG_TRUTH,
    HEADER_SIZE,
    MAGIC,
    MAX_TEXT_BYTES,
    TRAILER_SIZE,
    _Field,
)
from bus.messages import MESSAGE_TYPES, ControlVerb, NodeState
from bus.topics import ROOT
from bus.validate import LOG_MAX_FRAMES

#: Unit of a field from the suffix of its name (units are in every field name: docs/frames.md),
#: longest suffix first.
_SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_m_s2", "m/s^2"),
    ("_rad_s2", "rad/s^2"),
    ("_m_s", "m/s"),
    ("_rad_s", "rad/s"),
    ("_normalized", "1 (fraction of full thrust)"),
    ("_mono_ns", "ns (sender's CLOCK_MONOTONIC)"),
    ("_us", "us"),
    ("_nm", "N m"),
    ("_rad", "rad"),
    ("_m", "m"),
    ("_n", "N"),
)
_TYPES = {"u": ("u64", 8), "b": ("bool (u8 0/1)", 1), "e": ("u8 enum", 1), "s": ("u16 length", 2)}
_SPECIAL = {
    "finite": "finite only",
    "nan_ok": "NaN allowed (not computed); no infinity",
    "all_or_none": "all three NaN (not measured) or all finite",
    "nonneg_or_nan": "NaN (no sample) or finite >= 0",
}


def unit_of(name: str) -> str:
    """The unit a field's name declares ("" for counts, flags, enums and text)."""
    return next((u for suffix, u in _SUFFIX_UNITS if name.endswith(suffix)), "")


def _fields(fields: tuple[_Field, ...], start: int) -> tuple[list[dict[str, Any]], int]:
    out: list[dict[str, Any]] = []
    off = start
    for f in fields:
        if f.code == "f":
            size = 8 * f.n
            d: dict[str, Any] = {
                "name": f.name,
                "offset": off,
                "size": size,
                "type": "f64" if f.n == 1 else f"f64[{f.n}]",
                "unit": unit_of(f.name),
                "values": _SPECIAL[f.policy.value],
            }
        else:
            tname, size = _TYPES[f.code]
            d = {"name": f.name, "offset": off, "size": size, "type": tname, "unit": unit_of(f.name)}
            if f.code == "e":
                assert f.enum_cls is not None
                d["enum"] = f.enum_cls.__name__
            if f.code == "s":
                d["text"] = {
                    "encoding": "utf-8",
                    "max_bytes": f.max_bytes,
                    "pattern": f.pattern.pattern if f.pattern is not None else None,
                    "may_be_empty": f.allow_empty,
                }
        out.append(d)
        off += size
    return out, off


def wire_schema() -> dict[str, Any]:
    """The whole wire contract as one JSON-able document (module docstring)."""
    messages = []
    for cls in MESSAGE_TYPES:
        layout = _LAYOUTS[cls]
        fields, end = _fields(layout.block.fields, HEADER_SIZE)
        assert end - HEADER_SIZE == layout.block.size
        entry: dict[str, Any] = {
            "name": cls.__name__,
            "msg_type": cls.MSG_TYPE,
            "version": cls.VERSION,
            "doc": (cls.__doc__ or "").strip().splitlines()[0],
            "fixed_body_size": layout.block.size,
            "fields": fields,
            "struct": "<" + layout.block.struct.format.lstrip("<"),
        }
        if layout.truth:
            truth, tend = _fields(_TRUTH_FIELDS, end)
            entry["optional_blocks"] = [
                {
                    "name": "truth",
                    "present_when": f"flags & {FLAG_TRUTH}",
                    "size": tend - end,
                    "fields": truth,
                    "note": "the plant's ground truth, for recording only; a controller must ignore it",
                }
            ]
        if any(f.code == "s" for f in layout.block.fields):
            entry["strings"] = (
                "the UTF-8 bytes of every string field, in field order, follow the fixed body "
                "(and any optional block); each field above holds its byte length"
            )
        messages.append(entry)
    return {
        "title": "multirotor-bench wire contract",
        "generated_by": "python -m bus.schema (from bus/codec.py and bus/messages.py)",
        "byte_order": "little-endian, no padding",
        "frame": {
            "header": [
                {"name": "magic", "offset": 0, "size": 2, "type": "bytes", "value": MAGIC.decode()},
                {"name": "msg_type", "offset": 2, "size": 1, "type": "u8"},
                {"name": "version", "offset": 3, "size": 1, "type": "u8"},
                {"name": "flags", "offset": 4, "size": 1, "type": "u8", "bits": {"truth": FLAG_TRUTH}},
                {"name": "reserved", "offset": 5, "size": 1, "type": "u8", "value": 0},
                {"name": "body_len", "offset": 6, "size": 2, "type": "u16", "unit": "bytes"},
                {"name": "seq", "offset": 8, "size": 8, "type": "u64"},
                {"name": "t_sim_us", "offset": 16, "size": 8, "type": "i64", "unit": "us"},
                {"name": "t_mono_ns", "offset": 24, "size": 8, "type": "u64", "unit": "ns"},
            ],
            "header_struct": "<2sBBBBHQqQ",
            "header_size": HEADER_SIZE,
            "trailer": {
                "name": "crc32",
                "size": TRAILER_SIZE,
                "type": "u32",
                "algorithm": "CRC-32/ISO-HDLC (zlib.crc32) of every byte before it",
            },
            "total_size": f"{HEADER_SIZE} + body_len + {TRAILER_SIZE}",
            "answers": "a payload on the cmd key is a command frame, optionally followed by the "
            "ObserverMsg and the ReferenceMsg of the same tick, concatenated (at most 3 frames)",
            "log": "a payload on the log key is the plant's block of ticks: the frames of every state it "
            "published and every answer it received that cuts into whole frames (admitted or refused) since "
            "its last block, concatenated in that order "
            f"(at most {LOG_MAX_FRAMES} frames)",
            "max_text_bytes": MAX_TEXT_BYTES,
        },
        "enums": {e.__name__: {m.name: int(m.value) for m in e} for e in (NodeState, ControlVerb)},
        "keys": {
            "state": f"{ROOT}/<vehicle>/state",
            "cmd": f"{ROOT}/<vehicle>/cmd",
            "log": f"{ROOT}/<vehicle>/log",
            **{
                k: f"{ROOT}/<vehicle>/{k}/<node>"
                for k in ("event", "health", "alive", "outcome", "ctl", "ready")
            },
        },
        "messages": messages,
    }


def main() -> int:
    json.dump(wire_schema(), sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["unit_of", "wire_schema"]
