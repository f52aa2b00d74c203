"""A controller that imports nothing from this repository flies `bench up` by the wire contract alone."""

from __future__ import annotations

import ast
import contextlib
import importlib.util
import json
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
WIRE = ROOT / "examples" / "wire_controller.py"


def _module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("wire_controller_example", WIRE)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _wait_listening(port: int, timeout_s: float = 60.0) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
            return
        time.sleep(0.1)
    raise TimeoutError(f"router not listening on {port}")


def test_it_imports_only_zenoh_struct_and_the_standard_library() -> None:
    tree = ast.parse(WIRE.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert names <= {"__future__", "argparse", "math", "struct", "sys", "threading", "time", "zlib", "zenoh"}


def test_its_layouts_are_the_published_schema() -> None:
    """The constants a foreign controller copies from docs/wire_schema.json are the codec's."""
    mod = _module()
    schema = json.loads((ROOT / "docs" / "wire_schema.json").read_text())
    assert mod.HEADER.format == schema["frame"]["header_struct"]
    by_name = {m["name"]: m for m in schema["messages"]}
    for name, kind in (("StateMsg", mod.STATE), ("TorqueCommandMsg", mod.TORQUE), ("EventMsg", mod.EVENT),
                       ("ControlRequestMsg", mod.REQUEST), ("ControlReplyMsg", mod.REPLY)):  # fmt: skip
        m = by_name[name]
        assert (kind[0], kind[1]) == (m["msg_type"], m["version"]), name
        assert kind[2].size == m["fixed_body_size"], name
        assert kind[2].format.replace("1d", "d") == m["struct"].replace("1d", "d"), name
    assert (mod.VERB_START, mod.VERB_STOP, mod.VERB_KILL) == tuple(
        schema["enums"]["ControlVerb"][v] for v in ("START", "STOP", "KILL")
    )


@pytest.mark.sockets
@pytest.mark.slow
def test_the_wire_controller_flies_bench_up_to_completion(
    tmp_path: Path, free_port: Callable[[], int]
) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    bench = [sys.executable, "-m", "bench.cli"]
    sc = ["hover_smoke", "--set", "duration_s=3"]
    digest = subprocess.run(
        [*bench, "scenarios", "--digest", *sc], capture_output=True, text=True, check=True
    )
    router = subprocess.Popen(
        [*bench, "router", "--listen", ep], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        up = subprocess.Popen(
            [*bench, "up", *sc, "--connect", ep, "--remote", "controller", "--controller", "wire_pd",
             "--no-recorder", "--out", str(tmp_path), "--json"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        wire = subprocess.run(
            [sys.executable, str(WIRE), "--connect", ep, "--digest", digest.stdout.strip()],
            capture_output=True, text=True, timeout=150, cwd=tmp_path,
        )  # fmt: skip
        out, err = up.communicate(timeout=150)
    finally:
        router.terminate()
        router.wait(10)
    assert wire.returncode == 0, wire.stderr
    assert up.returncode == 0, err[-2000:]
    run = json.loads(out.strip().splitlines()[-1])
    assert run["controller"] == "wire_pd" and run["exit_reason"] == "completed"
    # a command computed from a state older than the plant admits is a matter of load, not of the
    # contract (benchmarks/loop.py measures lateness, #13): a fresh-clone CI run saw one of 1501
    # beside a loaded service test; a wrong seq echo would make most of them stale or late
    assert run["rejected_commands"] == 0 and run["loop"]["stale_commands"] <= 15
    assert run["metrics"]["z"]["rmse"] < 0.8  # it climbed the 1 m to the hover point
    assert "'states': 1501, 'commands': 1501, 'refused': 0" in wire.stdout


def test_a_remote_controller_label_that_is_a_path_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    from bench.cli import main

    argv = ["up", "hover_smoke", "--connect", "tcp/127.0.0.1:7447", "--remote", "controller",
            "--controller", "my/law.py:Law"]  # fmt: skip
    assert main(argv) == 2
    assert "the law's label" in capsys.readouterr().err
