"""`bench doctor`: is this machine ready to run the bench? Each check says ok / failed + the fix."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import re
import shutil
import socket
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str
    fix: str


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def check_zenoh() -> Check:
    fix = "reinstall: ./test.sh (recreates .venv from constraints.txt)"
    try:
        # lazy: the check is the import itself
        import zenoh

        port = _free_port()
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as session:
            zid = str(session.info.zid())
        return Check(
            "zenoh loopback session", True, f"eclipse-zenoh opened a peer on 127.0.0.1:{port} ({zid})", ""
        )
    except Exception as exc:  # noqa: BLE001 - doctor reports every failure
        return Check("zenoh loopback session", False, f"{type(exc).__name__}: {exc}", fix)


def check_mavsdk() -> Check:
    try:
        # lazy: the check is the import itself
        import mavsdk
        from mavsdk.asyncio import Mavsdk  # noqa: F401  (loads libcmavsdk through ctypes)

        return Check(
            "mavsdk library", True, f"mavsdk {getattr(mavsdk, '__version__', '?')} loaded libcmavsdk", ""
        )
    except Exception as exc:  # noqa: BLE001
        return Check(
            "mavsdk library", False, f"{type(exc).__name__}: {exc}", "pip install -c constraints.txt mavsdk"
        )


def check_pymavlink() -> Check:
    try:
        # lazy: the check is the import itself
        import serial  # noqa: F401  (pymavlink opens serial devices through it)
        from pymavlink.dialects.v20 import common  # noqa: F401

        return Check("pymavlink", True, "pymavlink (MAVLink 2 common dialect) and pyserial import", "")
    except Exception as exc:  # noqa: BLE001
        return Check(
            "pymavlink",
            False,
            f"{type(exc).__name__}: {exc}",
            "pip install -c constraints.txt pymavlink pyserial",
        )


def check_rerun() -> Check:
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    if not Path(exe).exists():
        return Check(
            "rerun viewer", False, "no `rerun` binary next to the interpreter", "pip install rerun-sdk"
        )
    try:
        out = subprocess.run([exe, "analytics", "config"], capture_output=True, text=True, timeout=30)
        text = out.stdout + out.stderr
        if out.returncode != 0:
            return Check("rerun viewer", False, f"`rerun analytics config` failed: {text.strip()[:200]}", "")
        enabled = bool(json.loads(out.stdout[out.stdout.index("{") :]).get("analytics_enabled", True))
        if enabled:
            return Check(
                "rerun viewer",
                False,
                f"analytics are ON (XDG_CONFIG_HOME={os.environ.get('XDG_CONFIG_HOME', '~/.config')})",
                "run through ./bench.sh (it runs `rerun analytics disable` into the project's .config)",
            )
        return Check("rerun viewer", True, f"{exe}, analytics off", "")
    except Exception as exc:  # noqa: BLE001
        return Check("rerun viewer", False, f"{type(exc).__name__}: {exc}", "pip install rerun-sdk")


def check_dependencies(dist: str = "multirotor-bench") -> Check:
    """Every runtime dependency the package declares is installed, at a version it accepts, and
    imports (the CLI imports all of them somewhere)."""
    name = "runtime dependencies"
    fix = "reinstall: ./test.sh (recreates .venv from constraints.txt)"
    try:
        requires = importlib.metadata.requires(dist) or []
    except importlib.metadata.PackageNotFoundError:
        return Check(name, False, f"{dist} is not installed", fix)
    modules = importlib.metadata.packages_distributions()
    by_dist: dict[str, list[str]] = {}
    for module, dists in modules.items():
        for d in dists:
            by_dist.setdefault(_canon(d), []).append(module)
    problems, ok = [], []
    for req in requires:
        spec, _, marker = req.partition(";")
        if "extra" in marker:
            continue
        dname = re.split(r"[<>=!~ \[]", spec.strip(), maxsplit=1)[0]
        try:
            version = importlib.metadata.version(dname)
        except importlib.metadata.PackageNotFoundError:
            problems.append(f"{dname} missing")
            continue
        bad = _unmet(spec.strip()[len(dname) :], version)
        if bad:
            problems.append(f"{dname} {version} does not meet {bad}")
            continue
        mods = sorted(m for m in by_dist.get(_canon(dname), []) if not m.startswith("_"))
        for m in mods[:1]:
            try:
                importlib.import_module(m)
            except Exception as exc:  # noqa: BLE001 - doctor reports every failure
                problems.append(f"{dname}: import {m} failed ({type(exc).__name__}: {exc})")
                break
        else:
            ok.append(f"{dname} {version}")
    if problems:
        return Check(name, False, "; ".join(problems), fix)
    return Check(name, True, ", ".join(ok), "")


def _canon(dist: str) -> str:
    return re.sub(r"[-_.]+", "-", dist).lower()


def _unmet(constraint: str, version: str) -> str:
    """The clauses of ``>=a,<b`` that ``version`` does not meet ("" if all met; numeric parts only)."""

    def key(v: str) -> tuple[int, ...]:
        return tuple(int(x) for x in re.findall(r"\d+", v)[:4])

    ops = {">=": lambda a, b: a >= b, ">": lambda a, b: a > b, "<=": lambda a, b: a <= b,
           "<": lambda a, b: a < b, "==": lambda a, b: a == b, "!=": lambda a, b: a != b}  # fmt: skip
    bad = []
    for clause in filter(None, (c.strip() for c in constraint.split(","))):
        m = re.match(r"(>=|<=|==|!=|>|<)\s*(\S+)", clause)
        if m and not ops[m.group(1)](key(version), key(m.group(2))):
            bad.append(clause)
    return ",".join(bad)


CHECKS: tuple[Callable[[], Check], ...] = (
    check_dependencies,
    check_zenoh,
    check_mavsdk,
    check_pymavlink,
    check_rerun,
)


def run_doctor() -> list[Check]:
    return [c() for c in CHECKS]
