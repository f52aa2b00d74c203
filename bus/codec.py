"""The one binary codec of the bus: ``encode(msg) -> bytes``, ``decode(data) -> Message``.

Wire layout (little-endian; full table in ``docs/bus.md``)::

    offset size  field
    0      2     magic b"MB"
    2      1     msg_type  (MSG_TYPE of the class)
    3      1     version   (VERSION of the class)
    4      1     flags     (bit 0: StateMsg carries TruthState; other bits must be 0)
    5      1     reserved  (must be 0)
    6      2     body_len  [bytes] u16
    8      8     seq       u64
    16     8     t_sim_us  i64
    24     8     t_mono_ns u64
    32     ...   body: fixed part (struct of the message's fields, strings as u16 lengths),
                 then the optional TruthState block, then the UTF-8 bytes of the strings
    end-4  4     CRC-32 (zlib) of everything before it, u32

Decoding checks, in order: size >= 36 (:class:`SizeError`), magic (:class:`MagicError`),
message type (:class:`UnknownTypeError`), version (:class:`VersionError`), total size =
36 + body_len (:class:`SizeError`), CRC (:class:`ChecksumError`), flags/reserved and the
body layout (:class:`FieldError` / :class:`SizeError`), then every field's domain
(:class:`NonFiniteError` for forbidden NaN/inf, :class:`FieldError` otherwise). The CRC makes
every single-bit flip and every burst of up to 32 bits detected, so a corrupted valid
message is never taken for another valid message. The same domain checks run in
:func:`encode` (raising :class:`EncodeError`), so an invalid record never leaves a process.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import operator
import re
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final, TypeVar

import numpy as np

from bus.errors import (
    ChecksumError,
    DecodeError,
    EncodeError,
    FieldError,
    MagicError,
    NonFiniteError,
    SizeError,
    UnknownTypeError,
    VersionError,
    WrongMessageError,
)
from bus.messages import (
    MAX_RECORD_BYTES,
    MESSAGE_TYPES,
    OUTCOME_KINDS,
    ControlReplyMsg,
    ControlRequestMsg,
    ControlVerb,
    EventMsg,
    HealthMsg,
    Message,
    NodeState,
    ObserverMsg,
    OutcomeMsg,
    RateCommandMsg,
    ReferenceMsg,
    StateMsg,
    TorqueCommandMsg,
    TruthState,
)
from bus.topics import NAME_PATTERN

MAGIC: Final = b"MB"
HEADER: Final = struct.Struct("<2sBBBBHQqQ")
HEADER_SIZE: Final = HEADER.size  # 32 bytes
TRAILER: Final = struct.Struct("<I")
TRAILER_SIZE: Final = TRAILER.size  # 4 bytes
#: Header flag: a :class:`TruthState` block follows the StateMsg fixed part.
FLAG_TRUTH: Final = 0x01
#: Largest UTF-8 byte length of a free-text string field (EventMsg.message, ControlReplyMsg.message).
MAX_TEXT_BYTES: Final = 1024

_TOKEN_RE = re.compile(r"[a-z0-9_]{1,32}")
_NAME_RE = re.compile(NAME_PATTERN)

M = TypeVar("M", bound=Message)


class _Policy(enum.Enum):
    """Which special float values a field admits."""

    FINITE = "finite"  # no NaN, no inf
    NAN_OK = "nan_ok"  # NaN allowed (documented meaning), inf refused
    ALL_OR_NONE = "all_or_none"  # a vector is all-NaN ("not measured") or all finite
    NONNEG_OR_NAN = "nonneg_or_nan"  # NaN ("no sample") or finite >= 0


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    code: str  # "f" float(s), "u" u64, "b" bool, "e" u8 enum, "s" string
    n: int = 1  # number of floats for "f" (1 = scalar)
    policy: _Policy = _Policy.FINITE
    enum_cls: type[enum.IntEnum] | None = None
    max_bytes: int = 0
    pattern: re.Pattern[str] | None = None  # None = free UTF-8 text
    allow_empty: bool = False


def _vec(name: str, n: int = 3, policy: _Policy = _Policy.FINITE) -> _Field:
    return _Field(name, "f", n, policy)


def _f64(name: str, policy: _Policy = _Policy.FINITE) -> _Field:
    return _Field(name, "f", 1, policy)


def _u64(name: str) -> _Field:
    return _Field(name, "u")


def _bool(name: str) -> _Field:
    return _Field(name, "b")


def _enum(name: str, cls: type[enum.IntEnum]) -> _Field:
    return _Field(name, "e", enum_cls=cls)


def _str(name: str, pattern: re.Pattern[str] | None, max_bytes: int, allow_empty: bool = False) -> _Field:
    return _Field(name, "s", pattern=pattern, max_bytes=max_bytes, allow_empty=allow_empty)


_FMT = {"f": "d", "u": "Q", "b": "B", "e": "B", "s": "H"}


def _float_problem(name: str, values: tuple[float, ...], policy: _Policy) -> tuple[bool, str] | None:
    """Return ``(non_finite, text)`` describing why ``values`` violate ``policy``, or None."""
    if math.inf in values or -math.inf in values:
        return True, f"{name}={values} must be finite" if policy is _Policy.FINITE else f"{name} is infinite"
    numbers = [v for v in values if v == v]  # NaN is the only float unequal to itself
    n_nan = len(values) - len(numbers)
    if policy is _Policy.FINITE:
        return None if n_nan == 0 else (True, f"{name}={values} must be finite")
    if policy is _Policy.NAN_OK:
        return None
    if policy is _Policy.ALL_OR_NONE:
        if n_nan in (0, len(values)):
            return None
        return True, f"{name}={values} must be all finite or all NaN (not measured)"
    # NONNEG_OR_NAN
    if all(v >= 0.0 for v in numbers):
        return None
    return False, f"{name}={values} must be >= 0 or NaN"


class _Block:
    """A fixed-size run of fields, with what is needed to pack, unpack and check it fast."""

    __slots__ = ("fields", "struct", "size", "slots", "finite_get", "special", "plain", "others")

    def __init__(self, fields: tuple[_Field, ...]) -> None:
        self.fields = fields
        fmt = "".join(f"{f.n}d" if f.code == "f" else _FMT[f.code] for f in fields)
        self.struct = struct.Struct("<" + fmt)
        self.size = self.struct.size
        slots: list[tuple[_Field, int]] = []  # every field with its start index in the flat tuple
        finite_idx: list[int] = []  # flat indices of every must-be-finite float
        special: list[tuple[_Field, int, int]] = []  # float fields with another policy: (field, start, stop)
        plain: list[tuple[str, int, int]] = []  # floats and u64 copied as is: (name, start, stop; 0 = scalar)
        others: list[tuple[_Field, int]] = []  # bools, enums, strings: need per-field conversion
        i = 0
        for f in fields:
            slots.append((f, i))
            if f.code == "f":
                if f.policy is _Policy.FINITE:
                    finite_idx.extend(range(i, i + f.n))
                else:
                    special.append((f, i, i + f.n))
                plain.append((f.name, i, 0 if f.n == 1 else i + f.n))
                i += f.n
            else:
                (plain.append((f.name, i, 0)) if f.code == "u" else others.append((f, i)))
                i += 1
        self.slots = tuple(slots)
        get = operator.itemgetter(*finite_idx) if finite_idx else None
        if len(finite_idx) == 1:
            only = finite_idx[0]
            self.finite_get: Callable[[Sequence[Any]], Any] | None = lambda flat: (flat[only],)
        else:
            self.finite_get = get
        self.special = tuple(special)
        self.plain = tuple(plain)
        self.others = tuple(others)

    def float_problem(self, flat: Sequence[Any]) -> tuple[bool, str] | None:
        """``(non_finite, text)`` for the first float field outside its domain, or None."""
        # Fast path: a sum of finite floats is finite unless it overflows (then the slow path
        # below finds nothing wrong field by field and the block is accepted).
        if self.finite_get is not None and not math.isfinite(sum(self.finite_get(flat))):
            for f, i in self.slots:
                if f.code == "f" and f.policy is _Policy.FINITE:
                    problem = _float_problem(f.name, tuple(flat[i : i + f.n]), f.policy)
                    if problem is not None:
                        return problem
        for f, a, b in self.special:
            values = tuple(flat[a:b])
            if f.policy is not _Policy.NONNEG_OR_NAN and math.isfinite(sum(values)):
                continue
            problem = _float_problem(f.name, values, f.policy)
            if problem is not None:
                return problem
        return None


@dataclass(frozen=True, slots=True)
class _Layout:
    cls: type[Any]
    block: _Block
    truth: bool = False  # StateMsg only: optional TruthState block
    # cross-field rule on the decoded keyword arguments: returns an error text or None
    cross: Callable[[dict[str, Any]], str | None] | None = None


def _state_cross(kw: dict[str, Any]) -> str | None:
    if (kw["fresh_xy"] or kw["fresh_z"]) and math.isnan(kw["position_ned_m"][0]):
        return "fresh_xy/fresh_z is True but position_ned_m is NaN (not measured)"
    return None


def _event_cross(kw: dict[str, Any]) -> str | None:
    if (kw["kind"] == "exit") != (kw["exit_reason"] != ""):
        return "exit_reason must be non-empty if and only if kind == 'exit'"
    return None


def _outcome_cross(kw: dict[str, Any]) -> str | None:
    if kw["kind"] not in OUTCOME_KINDS:
        return f"kind must be one of {OUTCOME_KINDS}"
    try:
        rec = json.loads(kw["record_json"])
    except ValueError as exc:
        return f"record_json is not JSON ({exc})"
    if not isinstance(rec, dict):
        return "record_json must be a JSON object"
    return None


def _layout(
    cls: type[Any],
    *fields: _Field,
    truth: bool = False,
    cross: Callable[[dict[str, Any]], str | None] | None = None,
) -> _Layout:
    declared = {f.name for f in dataclasses.fields(cls)} - {"seq", "t_sim_us", "t_mono_ns", "truth"}
    if declared != {f.name for f in fields}:  # a message edited without its layout
        diff = declared ^ {f.name for f in fields}
        raise AssertionError(f"codec layout of {cls.__name__} out of sync: {diff}")
    return _Layout(cls, _Block(fields), truth, cross)


_TRUTH_FIELDS: Final = (
    _vec("position_ned_m"),
    _vec("velocity_ned_m_s"),
    _vec("euler_rad"),
    _vec("body_rates_rad_s"),
    _vec("rotor_speed_rad_s", 4),
    _bool("rotor_saturated"),
    _vec("wind_ned_m_s"),
    _vec("disturbance_position_m_s2"),
    _vec("disturbance_attitude_rad_s2"),
)
_TRUTH: Final = _Block(_TRUTH_FIELDS)

_LAYOUTS: Final[dict[type[Any], _Layout]] = {
    StateMsg: _layout(
        StateMsg,
        _vec("position_ned_m", policy=_Policy.ALL_OR_NONE),
        _vec("velocity_ned_m_s", policy=_Policy.ALL_OR_NONE),
        _vec("euler_rad"),
        _vec("body_rates_rad_s"),
        _bool("fresh_xy"),
        _bool("fresh_z"),
        truth=True,
        cross=_state_cross,
    ),
    TorqueCommandMsg: _layout(
        TorqueCommandMsg,
        _u64("tick"),
        _u64("state_seq"),
        _u64("state_t_mono_ns"),
        _bool("armed"),
        _f64("thrust_n"),
        _vec("torque_nm"),
    ),
    RateCommandMsg: _layout(
        RateCommandMsg,
        _u64("tick"),
        _u64("state_seq"),
        _u64("state_t_mono_ns"),
        _bool("armed"),
        _vec("rates_sp_rad_s"),
        _f64("thrust_normalized"),
    ),
    ReferenceMsg: _layout(
        ReferenceMsg,
        _u64("tick"),
        _vec("position_ned_m"),
        _vec("velocity_ned_m_s"),
        _vec("acceleration_ned_m_s2"),
        _vec("euler_rad"),
        _vec("euler_rate_rad_s"),
        _vec("euler_accel_rad_s2"),
    ),
    ObserverMsg: _layout(
        ObserverMsg,
        _u64("tick"),
        _vec("sliding_attitude_rad_s", policy=_Policy.NAN_OK),
        _vec("sliding_position_m_s", policy=_Policy.NAN_OK),
        _vec("disturbance_est_attitude_rad_s2", policy=_Policy.NAN_OK),
        _vec("disturbance_est_position_m_s2", policy=_Policy.NAN_OK),
        _vec("velocity_est_ned_m_s", policy=_Policy.NAN_OK),
        _vec("euler_sp_rad", policy=_Policy.NAN_OK),
    ),
    EventMsg: _layout(
        EventMsg,
        _str("kind", _TOKEN_RE, 32),
        _str("message", None, MAX_TEXT_BYTES, allow_empty=True),
        _str("exit_reason", _TOKEN_RE, 32, allow_empty=True),
        cross=_event_cross,
    ),
    HealthMsg: _layout(
        HealthMsg,
        _str("node", _NAME_RE, 32),
        _enum("state", NodeState),
        _f64("latency_p50_us", _Policy.NONNEG_OR_NAN),
        _f64("latency_p99_us", _Policy.NONNEG_OR_NAN),
        _f64("latency_max_us", _Policy.NONNEG_OR_NAN),
        _u64("ticks"),
        _u64("missed_deadlines"),
        _u64("dropped"),
        _u64("rejected"),
    ),
    ControlRequestMsg: _layout(
        ControlRequestMsg,
        _enum("verb", ControlVerb),
        _str("requester", _NAME_RE, 32),
    ),
    ControlReplyMsg: _layout(
        ControlReplyMsg,
        _enum("verb", ControlVerb),
        _bool("accepted"),
        _str("node", _NAME_RE, 32),
        _enum("state", NodeState),
        _str("message", None, MAX_TEXT_BYTES, allow_empty=True),
    ),
    OutcomeMsg: _layout(
        OutcomeMsg,
        _str("node", _NAME_RE, 32),
        _str("kind", _TOKEN_RE, 32),
        _str("record_json", None, MAX_RECORD_BYTES),
        cross=_outcome_cross,
    ),
}
_BY_TYPE: Final[dict[int, _Layout]] = {cls.MSG_TYPE: _LAYOUTS[cls] for cls in MESSAGE_TYPES}
assert len(_BY_TYPE) == len(MESSAGE_TYPES) == len(_LAYOUTS), "duplicate MSG_TYPE"


# ----------------------------------------------------------------------------- fast paths
# Every message without strings or enums (state, commands, reference, observer: the ones sent
# every tick) also gets a generated straight-line encoder and decoder: one precompiled
# ``struct.Struct`` for header + body, one pack/unpack call, the float domain checked by a sum
# per policy (a sum of finite floats is finite unless it overflows), CRC-32 by ``zlib``. The
# fast paths only ever *accept*: whenever anything looks wrong (a NaN where it is not allowed,
# a numpy integer, a wrong-length vector, an overflowing sum, ...) they return None and the
# generic path above/below runs, which either accepts the very same bytes/record or raises
# the precise error. So the error behaviour is exactly the generic one.
#: Cross-field rules of the fast paths, over the generated variable names (``f_<field>_<i>``).
_FAST_CROSS: Final[dict[type[Any], str]] = {
    StateMsg: "(f_fresh_xy or f_fresh_z) and f_position_ned_m_0 != f_position_ned_m_0",
}
_INFS: Final = frozenset((math.inf, -math.inf))


class _FastCodec:
    """Generated straight-line ``encode(msg) -> bytes | None`` and decoders of one layout.

    ``decoders`` maps the first 8 wire bytes (magic, type, version, flags, reserved, body_len)
    of each variant (StateMsg: without / with truth) to ``decode(buf) -> msg | None``, which
    checks the total size and the CRC itself, unpacks stamps + body + CRC in one call and
    builds the record through its slots.
    """

    __slots__ = ("encode", "decoders", "source")

    def __init__(self, layout: _Layout) -> None:
        cls = layout.cls
        main = ("f_", layout.block)
        ns: dict[str, Any] = {
            "isfinite": math.isfinite,
            "crc32": zlib.crc32,
            "CRC": TRAILER,
            "INFS": _INFS,
            "MAGIC": MAGIC,
            "MV": memoryview,
            "new": object.__new__,
            "cls": cls,
            "TruthState": TruthState,
        }
        for c in (cls, TruthState):  # the slots' member descriptors (see bus.messages._install_fast_init)
            for f in dataclasses.fields(c):
                ns[f"set_{c.__name__}_{f.name}"] = c.__dict__[f.name].__set__
        src: list[str] = []
        dec_names: dict[bytes, str] = {}
        variants = [(False, [main])] + ([(True, [main, ("t_", _TRUTH)])] if layout.truth else [])
        for with_truth, bl in variants:
            body_fmt = "".join(_body_format(b) for _, b in bl)
            body_len = sum(b.size for _, b in bl)
            total = HEADER_SIZE + body_len + TRAILER_SIZE
            flags = FLAG_TRUTH if with_truth else 0
            sfx = "_truth" if with_truth else ""
            ns["ENC" + sfx] = struct.Struct(HEADER.format + body_fmt)
            ns["DEC" + sfx] = dec = struct.Struct("<8xQqQ" + body_fmt + "I")
            assert dec.size == total
            key = HEADER.pack(MAGIC, cls.MSG_TYPE, cls.VERSION, flags, 0, body_len, 0, 0, 0)[:8]
            names = ", ".join(v for p, b in bl for v in _block_vars(p, b))
            cross = [f"    if {_FAST_CROSS[cls]}: return None"] if cls in _FAST_CROSS else []
            # -- decode: size, CRC, one unpack, domain checks, construction through the slots
            src.append(f"def dec{sfx}(buf):")
            src.append(f"    if len(buf) != {total}: return None")
            src.append(f"    seq, t_sim_us, t_mono_ns, {names}, crc = DEC{sfx}.unpack_from(buf)")
            src.append(f"    if crc != crc32(MV(buf)[:{total - TRAILER_SIZE}]): return None")
            for p, b in bl:
                src.extend("    " + line for line in _block_checks(p, b, decoding=True))
            src.extend(cross)
            if with_truth:
                src.append("    truth = new(TruthState)")
                src.extend("    " + line for line in _block_sets("t_", _TRUTH, "truth", "TruthState"))
            src.append("    o = new(cls)")
            for h in ("seq", "t_sim_us", "t_mono_ns"):
                src.append(f"    set_{cls.__name__}_{h}(o, {h})")
            src.extend("    " + line for line in _block_sets("f_", layout.block, "o", cls.__name__))
            if layout.truth:
                src.append(f"    set_{cls.__name__}_truth(o, {'truth' if with_truth else 'None'})")
            src.append("    return o")
            # -- encode (called inside the try of enc)
            ename = "enc_truth" if with_truth else "enc_plain"
            src.append(f"def {ename}(msg, seq, t_sim_us, t_mono_ns{', truth' if with_truth else ''}):")
            for p, b in bl:
                src.extend("    " + line for line in _block_loads(p, b, "truth" if p == "t_" else "msg"))
                src.extend("    " + line for line in _block_checks(p, b, decoding=False))
            src.extend(cross)
            head = f"MAGIC, {cls.MSG_TYPE}, {cls.VERSION}, {flags}, 0, {body_len}, seq, t_sim_us, t_mono_ns"
            src.append(f"    data = ENC{sfx}.pack({head}, {names})")
            src.append("    return data + CRC.pack(crc32(data))")
            dec_names[key] = "dec" + sfx
        src.append("def enc(msg):")
        src.append("    try:")
        src.append("        seq = msg.seq; t_sim_us = msg.t_sim_us; t_mono_ns = msg.t_mono_ns")
        src.append(
            "        if type(seq) is not int or type(t_sim_us) is not int or type(t_mono_ns) is not int:"
        )
        src.append("            return None")
        if layout.truth:
            src.append("        truth = msg.truth")
            src.append("        if truth is None: return enc_plain(msg, seq, t_sim_us, t_mono_ns)")
            src.append("        if type(truth) is not TruthState: return None")
            src.append("        return enc_truth(msg, seq, t_sim_us, t_mono_ns, truth)")
        else:
            src.append("        return enc_plain(msg, seq, t_sim_us, t_mono_ns)")
        src.append("    except Exception:  # anything odd: the generic path names the problem")
        src.append("        return None")
        self.source = "\n".join(src) + "\n"
        exec(compile(self.source, f"<bus.codec fast {cls.__name__}>", "exec"), ns)
        self.encode: Callable[[Any], bytes | None] = ns["enc"]
        self.decoders: dict[bytes, Callable[[bytes], Any]] = {k: ns[v] for k, v in dec_names.items()}


def _block_sets(prefix: str, block: _Block, obj: str, cname: str) -> list[str]:
    """Source lines storing the decoded variables into ``obj``'s slots."""
    out = []
    for f in block.fields:
        vs = _field_vars(prefix, f)
        if f.code == "f" and f.n > 1:
            value = f"({', '.join(vs)})"
        elif f.code == "b":
            value = f"{vs[0]} == 1"
        else:
            value = vs[0]
        out.append(f"set_{cname}_{f.name}({obj}, {value})")
    return out


def _body_format(block: _Block) -> str:
    return "".join(f"{f.n}d" if f.code == "f" else "B" if f.code == "b" else "Q" for f in block.fields)


def _field_vars(prefix: str, f: _Field) -> list[str]:
    if f.code == "f" and f.n > 1:
        return [f"{prefix}{f.name}_{j}" for j in range(f.n)]
    return [f"{prefix}{f.name}"]


def _block_vars(prefix: str, block: _Block) -> list[str]:
    return [v for f in block.fields for v in _field_vars(prefix, f)]


def _block_loads(prefix: str, block: _Block, obj: str) -> list[str]:
    """Source lines reading ``obj``'s fields into variables (a vector must unpack to n items)."""
    # "a, b, c = obj.v" raises (caught by the caller) unless the vector has exactly n items
    return [
        f"{', '.join(_field_vars(prefix, f))}, = {obj}.{f.name}"
        if f.code == "f" and f.n > 1
        else f"{prefix}{f.name} = {obj}.{f.name}"
        for f in block.fields
    ]


def _block_checks(prefix: str, block: _Block, *, decoding: bool) -> list[str]:
    """Source lines returning None unless every field of the block is in its domain."""
    lines: list[str] = []
    finite: list[str] = []
    for f in block.fields:
        vs = _field_vars(prefix, f)
        if f.code == "u":
            if not decoding:  # a u64 read by struct is always in range
                lines.append(f"if type({vs[0]}) is not int: return None")
        elif f.code == "b":
            v = vs[0]
            lines.append(
                f"if {v} > 1: return None"
                if decoding
                else f"if {v} is not True and {v} is not False: return None"
            )
        elif f.code == "f":
            if f.policy is _Policy.FINITE:
                finite.extend(vs)
            elif f.policy is _Policy.ALL_OR_NONE:
                all_nan = " and ".join(f"{v} != {v}" for v in vs)
                lines.append(f"if not isfinite({' + '.join(vs)}) and not ({all_nan}): return None")
            elif f.policy is _Policy.NAN_OK:
                any_inf = " or ".join(f"{v} in INFS" for v in vs)
                lines.append(f"if not isfinite({' + '.join(vs)}) and ({any_inf}): return None")
            else:
                raise AssertionError(f"no fast path for policy {f.policy}")
        else:
            raise AssertionError(f"no fast path for field code {f.code!r}")
    if finite:
        lines.insert(0, f"if not isfinite({' + '.join(finite)}): return None")
    return lines


def _fast_codec(layout: _Layout) -> _FastCodec | None:
    if all(f.code in "fub" for f in layout.block.fields):
        return _FastCodec(layout)
    return None


_FAST: Final[dict[type[Any], _FastCodec]] = {
    cls: fc for cls, lay in _LAYOUTS.items() if (fc := _fast_codec(lay)) is not None
}
#: First 8 wire bytes of every fast-decodable variant -> its decoder.
_FAST_DECODE: Final[dict[bytes, Callable[[bytes], Any]]] = {
    key: dec for fc in _FAST.values() for key, dec in fc.decoders.items()
}


# ----------------------------------------------------------------------------- checks
def _string_problem(f: _Field, text: str, nbytes: int) -> str | None:
    if nbytes == 0:
        return None if f.allow_empty else f"{f.name} must not be empty"
    if nbytes > f.max_bytes:
        return f"{f.name} is {nbytes} bytes, more than {f.max_bytes}"
    if f.pattern is not None and f.pattern.fullmatch(text) is None:
        return f"{f.name}={text!r} must match {f.pattern.pattern}"
    if f.pattern is None and "\x00" in text:
        return f"{f.name} must not contain NUL"
    return None


# ----------------------------------------------------------------------------- encode
def _as_int(v: Any, what: str, lo: int, hi: int) -> int:
    if isinstance(v, bool | float):
        raise EncodeError(f"{what}={v!r} is not an integer")
    try:
        iv = operator.index(v)
    except TypeError:
        raise EncodeError(f"{what}={v!r} is not an integer") from None
    if not lo <= iv < hi:
        raise EncodeError(f"{what}={iv} outside [{lo}, {hi})")
    return iv


def _pack_block(block: _Block, obj: Any, texts: list[bytes]) -> bytes:
    """Flatten, check and pack ``obj``'s fields; append string bytes to ``texts``."""
    cname = type(obj).__name__
    flat: list[Any] = []
    for f in block.fields:
        v = getattr(obj, f.name)
        code = f.code
        if code == "f":
            if f.n == 1:
                flat.append(v)
            else:
                try:
                    if len(v) != f.n:
                        raise EncodeError(f"{cname}.{f.name} has {len(v)} components, expected {f.n}")
                except TypeError:
                    raise EncodeError(f"{cname}.{f.name}={v!r} is not a vector of {f.n} floats") from None
                flat.extend(v)
        elif code == "u":
            flat.append(_as_int(v, f"{cname}.{f.name}", 0, 2**64))
        elif code == "b":
            if not isinstance(v, bool | np.bool_):
                raise EncodeError(f"{cname}.{f.name}={v!r} is not a bool")
            flat.append(1 if v else 0)
        elif code == "e":
            assert f.enum_cls is not None
            try:
                flat.append(int(f.enum_cls(v)))
            except ValueError:
                raise EncodeError(f"{cname}.{f.name}={v!r} is not a {f.enum_cls.__name__}") from None
        else:  # string
            if not isinstance(v, str):
                raise EncodeError(f"{cname}.{f.name}={v!r} is not a str")
            raw = v.encode("utf-8")
            problem_s = _string_problem(f, v, len(raw))
            if problem_s is not None:
                raise EncodeError(f"{cname}: {problem_s}")
            flat.append(len(raw))
            texts.append(raw)
    try:
        problem = block.float_problem(flat)
        if problem is not None:
            raise EncodeError(f"{cname}: {problem[1]}")
        return block.struct.pack(*flat)
    except (TypeError, struct.error) as exc:
        raise EncodeError(f"{cname}: a float field holds a non-number ({exc})") from None


def encode(msg: Message) -> bytes:
    """Serialise one message to its wire bytes (header + body + CRC-32).

    Parameters
    ----------
    msg : Message
        Any record of :mod:`bus.messages`. Every field is checked against its documented
        domain (finite floats, NaN only where the message says what it means, ranges of
        integers, name/text rules). Vectors may be tuples, lists or numpy arrays.

    Returns
    -------
    bytes
        ``HEADER_SIZE + body + TRAILER_SIZE`` bytes.

    Raises
    ------
    EncodeError
        A field is outside its domain (e.g. a NaN torque), or ``msg`` is not a bus message.

    Examples
    --------
    >>> from bus.messages import EventMsg
    >>> data = encode(EventMsg(seq=1, t_sim_us=0, t_mono_ns=0, kind="arm", message="armed"))
    >>> decode(data).kind
    'arm'
    """
    fast = _FAST.get(type(msg))
    if fast is not None:
        data = fast.encode(msg)
        if data is not None:
            return data
    layout = _LAYOUTS.get(type(msg))
    if layout is None:
        raise EncodeError(f"not a bus message: {type(msg).__name__}")
    cname = layout.cls.__name__
    texts: list[bytes] = []
    parts = [_pack_block(layout.block, msg, texts)]
    if layout.cross is not None:
        problem_x = layout.cross({f.name: getattr(msg, f.name) for f in layout.block.fields})
        if problem_x is not None:
            raise EncodeError(f"{cname}: {problem_x}")
    flags = 0
    if layout.truth:
        truth = getattr(msg, "truth", None)
        if truth is not None:
            if not isinstance(truth, TruthState):
                raise EncodeError(f"{cname}.truth must be a TruthState or None, got {type(truth).__name__}")
            parts.append(_pack_block(_TRUTH, truth, []))
            flags |= FLAG_TRUTH
    parts.extend(texts)
    body = b"".join(parts)
    if len(body) > 0xFFFF:
        raise EncodeError(f"{cname} body is {len(body)} bytes, more than 65535")
    head = HEADER.pack(
        MAGIC,
        layout.cls.MSG_TYPE,
        layout.cls.VERSION,
        flags,
        0,
        len(body),
        _as_int(msg.seq, f"{cname}.seq", 0, 2**64),
        _as_int(msg.t_sim_us, f"{cname}.t_sim_us", -(2**63), 2**63),
        _as_int(msg.t_mono_ns, f"{cname}.t_mono_ns", 0, 2**64),
    )
    data = head + body
    return data + TRAILER.pack(zlib.crc32(data))


# ----------------------------------------------------------------------------- decode
def _unpack_block(
    cname: str, block: _Block, buf: bytes, offset: int, kw: dict[str, Any]
) -> list[tuple[_Field, int]]:
    """Unpack and check one block into ``kw``; return the string fields with their byte lengths."""
    flat = block.struct.unpack_from(buf, offset)
    problem = block.float_problem(flat)
    if problem is not None:
        raise (NonFiniteError if problem[0] else FieldError)(f"{cname}: {problem[1]}")
    for name, a, b in block.plain:
        kw[name] = flat[a:b] if b else flat[a]
    strings: list[tuple[_Field, int]] = []
    for f, i in block.others:
        code = f.code
        if code == "b":
            raw = flat[i]
            if raw > 1:
                raise FieldError(f"{cname}.{f.name}: boolean byte {raw} is neither 0 nor 1")
            kw[f.name] = raw == 1
        elif code == "e":
            assert f.enum_cls is not None
            try:
                kw[f.name] = f.enum_cls(flat[i])
            except ValueError:
                raise FieldError(f"{cname}.{f.name}: {flat[i]} is not a {f.enum_cls.__name__}") from None
        else:
            strings.append((f, flat[i]))
    return strings


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Parse and validate wire bytes into the message they carry.

    Parameters
    ----------
    data : bytes-like
        One Zenoh payload (``sample.payload.to_bytes()``).

    Returns
    -------
    Message
        A frozen record of :mod:`bus.messages`; all its floats obey their documented domain.

    Raises
    ------
    DecodeError
        A narrow subclass naming what is wrong: :class:`SizeError`, :class:`MagicError`,
        :class:`UnknownTypeError`, :class:`VersionError`, :class:`ChecksumError`,
        :class:`FieldError`, :class:`NonFiniteError`.
    """
    buf = bytes(data)  # no copy if already bytes
    fast = _FAST_DECODE.get(buf[:8])
    if fast is not None:
        fmsg: Message | None = fast(buf)
        if fmsg is not None:
            return fmsg
    # generic path: also the one that names the problem of anything the fast path declined
    n = len(buf)
    if n < HEADER_SIZE + TRAILER_SIZE:
        raise SizeError(f"{n} bytes, shorter than header + CRC ({HEADER_SIZE + TRAILER_SIZE})")
    magic, mtype, version, flags, reserved, body_len, seq, t_sim_us, t_mono_ns = HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise MagicError(f"magic {magic!r} is not {MAGIC!r}")
    layout = _BY_TYPE.get(mtype)
    if layout is None:
        raise UnknownTypeError(f"unknown message type {mtype}")
    cls = layout.cls
    name = cls.__name__
    if version != cls.VERSION:
        raise VersionError(f"{name} version {version}, this build speaks version {cls.VERSION}")
    if n != HEADER_SIZE + body_len + TRAILER_SIZE:
        raise SizeError(f"{name}: {n} bytes but header says {HEADER_SIZE + body_len + TRAILER_SIZE}")
    if TRAILER.unpack_from(buf, n - TRAILER_SIZE)[0] != zlib.crc32(memoryview(buf)[: n - TRAILER_SIZE]):
        raise ChecksumError(f"{name}: CRC-32 mismatch")
    if reserved != 0 or flags & ~(FLAG_TRUTH if layout.truth else 0):
        raise FieldError(f"{name}: flags 0x{flags:02x} / reserved 0x{reserved:02x} not allowed")
    has_truth = bool(flags & FLAG_TRUTH)
    block = layout.block
    fixed_len = block.size + (_TRUTH.size if has_truth else 0)
    if body_len < fixed_len:
        raise SizeError(f"{name}: body {body_len} bytes, layout needs at least {fixed_len}")
    kw: dict[str, Any] = {"seq": seq, "t_sim_us": t_sim_us, "t_mono_ns": t_mono_ns}
    strings = _unpack_block(name, block, buf, HEADER_SIZE, kw)
    pos = HEADER_SIZE + block.size
    if has_truth:
        tkw: dict[str, Any] = {}
        _unpack_block("TruthState", _TRUTH, buf, pos, tkw)
        kw["truth"] = TruthState(**tkw)
        pos += _TRUTH.size
    if strings:
        if fixed_len + sum(length for _, length in strings) != body_len:
            raise SizeError(f"{name}: string lengths disagree with body_len {body_len}")
        for f, length in strings:
            raw = buf[pos : pos + length]
            pos += length
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise FieldError(f"{name}.{f.name} is not valid UTF-8") from None
            problem = _string_problem(f, text, length)
            if problem is not None:
                raise FieldError(f"{name}: {problem}")
            kw[f.name] = text
    elif body_len != fixed_len:
        raise SizeError(f"{name}: body {body_len} bytes, layout has {fixed_len}")
    if layout.cross is not None:
        problem_x = layout.cross(kw)
        if problem_x is not None:
            raise FieldError(f"{name}: {problem_x}")
    msg: Message = cls(**kw)
    return msg


def split_frames(data: bytes | bytearray | memoryview, max_frames: int) -> list[bytes]:
    """Cut a payload of complete messages back to back (an answer: command, observer record,
    reference) into one ``bytes`` per message, by each header's ``body_len``.

    Only the framing is checked here (each frame is then decoded on its own, CRC and all).

    Raises
    ------
    SizeError
        Empty, a frame shorter than header + CRC or running past the end, or more than
        ``max_frames`` frames.
    """
    buf = bytes(data)
    frames: list[bytes] = []
    pos, n = 0, len(buf)
    while pos < n:
        if len(frames) == max_frames:
            raise SizeError(f"more than {max_frames} messages in one payload")
        if n - pos < HEADER_SIZE + TRAILER_SIZE:
            raise SizeError(f"{n - pos} trailing bytes, shorter than header + CRC")
        end = pos + HEADER_SIZE + int.from_bytes(buf[pos + 6 : pos + 8], "little") + TRAILER_SIZE
        if end > n:
            raise SizeError(f"a message of {end - pos} bytes runs past the payload's end ({n - pos} left)")
        frames.append(buf[pos:end])
        pos = end
    if not frames:
        raise SizeError("empty payload")
    return frames


def decode_as(data: bytes | bytearray | memoryview, cls: type[M]) -> M:
    """Decode ``data`` and require it to be a ``cls`` (e.g. a plant expecting only commands).

    Parameters
    ----------
    data : bytes-like
        One payload.
    cls : type
        Expected message class, e.g. ``StateMsg``.

    Raises
    ------
    WrongMessageError
        Valid message of another type (a :class:`DecodeError`).
    DecodeError
        Anything :func:`decode` raises.
    """
    msg = decode(data)
    if not isinstance(msg, cls):
        raise WrongMessageError(f"expected {cls.__name__}, got {type(msg).__name__}")
    return msg


def encoded_size(cls: type[Message], *, with_truth: bool = False, text_bytes: int = 0) -> int:
    """Wire size [bytes] of a ``cls`` message (string fields adding ``text_bytes`` in total).

    Parameters
    ----------
    cls : type
        A message class.
    with_truth : bool
        StateMsg only: include the :class:`TruthState` block.
    text_bytes : int
        Total UTF-8 bytes of the string fields.
    """
    layout = _LAYOUTS[cls]
    body = layout.block.size + (_TRUTH.size if with_truth and layout.truth else 0) + text_bytes
    return HEADER_SIZE + body + TRAILER_SIZE


__all__ = [
    "FLAG_TRUTH",
    "HEADER",
    "HEADER_SIZE",
    "MAGIC",
    "MAX_TEXT_BYTES",
    "TRAILER_SIZE",
    "DecodeError",
    "decode",
    "decode_as",
    "encode",
    "encoded_size",
]
