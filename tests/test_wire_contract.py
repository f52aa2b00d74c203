"""The wire contract: docs/wire_schema.json is what the codec does, and a layout never changes
under the same version (golden bytes per message type and version).

A failing golden test means a message's bytes changed. If that is intended, bump the message's
``VERSION`` in bus/messages.py (old readers then refuse it instead of misreading it) and write
the new golden file with ``BENCH_WRITE_GOLDEN=1 pytest tests/test_wire_contract.py``; the old
version's file stays, as the record of what it was.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import pytest

from bus.codec import _LAYOUTS, _TRUTH_FIELDS, decode, encode
from bus.messages import MESSAGE_TYPES, TruthState
from bus.schema import unit_of, wire_schema

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).parent / "data" / "wire_golden"
SCHEMA = ROOT / "docs" / "wire_schema.json"

#: String fields get valid values of their own rules; everything else is generated.
_TEXT = {
    "kind": "exit",
    "exit_reason": "completed",
    "message": "run ended: t = 5 s, ψ held",  # multi-byte UTF-8 on purpose
    "node": "plant",
    "requester": "operator",
}


def _values(fields: Any, start: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    x = start
    for f in fields:
        if f.code == "f":
            vals = tuple(x + 0.125 * k for k in range(f.n))
            out[f.name] = vals[0] if f.n == 1 else vals
            x += 1.0
        elif f.code == "u":
            out[f.name] = 1_000_003 + len(out)
        elif f.code == "b":
            out[f.name] = True
        elif f.code == "e":
            assert f.enum_cls is not None
            out[f.name] = list(f.enum_cls)[1]
        else:
            out[f.name] = _TEXT.get(f.name, "x")
    return out


def example(cls: type[Any], truth: bool = False) -> Any:
    """One fixed, valid message of ``cls`` that sets every field to a distinct value."""
    kw = _values(_LAYOUTS[cls].block.fields, 0.5)
    if cls.__name__ == "OutcomeMsg":
        kw["kind"], kw["record_json"] = "outcome", '{"exit_reason": "completed", "t_s": 5.0}'
    if truth:
        kw["truth"] = TruthState(**_values(_TRUTH_FIELDS, 40.25))
    return cls(seq=7, t_sim_us=-2_000, t_mono_ns=123_456_789_012, **kw)


CASES = [(c, False) for c in MESSAGE_TYPES] + [(c, True) for c in MESSAGE_TYPES if _LAYOUTS[c].truth]


def _golden(cls: type[Any], truth: bool) -> Path:
    return GOLDEN / f"{cls.__name__}{'+truth' if truth else ''}.v{cls.VERSION}.hex"


@pytest.mark.parametrize(("cls", "truth"), CASES, ids=lambda c: getattr(c, "__name__", str(c)))
def test_each_message_encodes_to_its_golden_bytes_and_back(cls: type[Any], truth: bool) -> None:
    msg = example(cls, truth)
    data = encode(msg)
    path = _golden(cls, truth)
    if os.environ.get("BENCH_WRITE_GOLDEN") == "1" and not path.exists():
        path.write_text(data.hex() + "\n")
    assert path.exists(), (
        f"no golden bytes for {cls.__name__} v{cls.VERSION}: BENCH_WRITE_GOLDEN=1 (module doc)"
    )
    golden = bytes.fromhex(path.read_text().strip())
    assert data == golden, (
        f"{cls.__name__} v{cls.VERSION} encodes differently from its golden bytes: a layout change "
        "needs a VERSION bump (module docstring)"
    )
    assert decode(golden) == msg


def test_the_checked_in_schema_is_the_generated_one() -> None:
    hint = "regenerate: python -m bus.schema > docs/wire_schema.json"
    assert json.loads(SCHEMA.read_text()) == wire_schema(), hint


@pytest.mark.parametrize(("cls", "truth"), CASES, ids=lambda c: getattr(c, "__name__", str(c)))
def test_the_schema_alone_decodes_the_golden_bytes(cls: type[Any], truth: bool) -> None:
    """What a reader in another language does with docs/wire_schema.json: header, CRC, offsets."""
    schema = json.loads(SCHEMA.read_text())
    frame = schema["frame"]
    m = next(x for x in schema["messages"] if x["name"] == cls.__name__)
    data = bytes.fromhex(_golden(cls, truth).read_text().strip())
    magic, mtype, version, flags, _res, body_len, seq, t_sim, t_mono = struct.unpack_from(
        frame["header_struct"], data
    )
    assert (magic.decode(), mtype, version) == (frame["header"][0]["value"], m["msg_type"], m["version"])
    assert len(data) == frame["header_size"] + body_len + frame["trailer"]["size"]
    assert struct.unpack_from("<I", data, len(data) - 4)[0] == zlib.crc32(data[:-4])
    want = example(cls, truth)
    assert (seq, t_sim, t_mono) == (want.seq, want.t_sim_us, want.t_mono_ns)
    fixed = struct.unpack_from(m["struct"], data, frame["header_size"])
    assert struct.calcsize(m["struct"]) == m["fixed_body_size"]
    i = 0
    texts = []
    for f in m["fields"]:
        n = int(f["type"][4:-1]) if f["type"].startswith("f64[") else 1
        got = fixed[i : i + n]
        i += n
        value = getattr(want, f["name"])
        if f["type"].startswith("f64"):
            assert got == (value if n > 1 else (value,)), f["name"]
            assert struct.unpack_from("<" + "d" * n, data, f["offset"]) == got  # the offset is right
        elif f["type"] == "u16 length":
            texts.append((f["name"], got[0]))
        else:
            assert got[0] == int(value), f["name"]
    off = frame["header_size"] + m["fixed_body_size"]
    if truth:
        off += m["optional_blocks"][0]["size"]
    assert flags == (1 if truth else 0)
    for name, n in texts:
        assert data[off : off + n].decode("utf-8") == getattr(want, name)
        off += n
    assert off == len(data) - 4


def test_every_float_field_names_its_unit() -> None:
    for cls in MESSAGE_TYPES:
        for f in [*_LAYOUTS[cls].block.fields, *(_TRUTH_FIELDS if _LAYOUTS[cls].truth else ())]:
            if f.code == "f":
                assert unit_of(f.name), f"{cls.__name__}.{f.name}: no unit suffix (docs/frames.md)"


def test_a_message_type_and_version_is_never_reused_for_another_layout() -> None:
    """Every golden file of a type decodes only under its own version: the files on disk are the history."""
    for path in GOLDEN.glob("*.hex"):
        name, version = path.stem.split(".v")
        cls = next(c for c in MESSAGE_TYPES if c.__name__ == name.removesuffix("+truth"))
        data = bytes.fromhex(path.read_text().strip())
        assert data[3] == int(version)
        if int(version) == cls.VERSION:
            assert dataclasses.is_dataclass(decode(data))
