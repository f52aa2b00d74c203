"""`bench doctor`: is this machine ready to run the bench? Each check says ok / failed + the fix."""

from __future__ import annotations

import json
import os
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
        from pymavlink.dialects.v20 import common  # noqa: F401

        return Check("pymavlink", True, "pymavlink (MAVLink 2 common dialect) imports", "")
    except Exception as exc:  # noqa: BLE001
        return Check(
            "pymavlink", False, f"{type(exc).__name__}: {exc}", "pip install -c constraints.txt pymavlink"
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


CHECKS: tuple[Callable[[], Check], ...] = (check_zenoh, check_mavsdk, check_pymavlink, check_rerun)


def run_doctor() -> list[Check]:
    return [c() for c in CHECKS]
