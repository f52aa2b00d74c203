"""Bad input exits 2 with the file and key, never a traceback, and never turns a safety check off
(issue #14, item 7). The two properties at the end fuzz scenario documents and ``--set`` strings."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from nodes.plant import PlantNodeConfig
from scenarios.model import SCENARIO_DIR, Scenario
from scenarios.schema import describe
from tests.cli import bench_rc

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "duration_s=0.02", "--no-record"]


def test_a_binary_file_or_a_directory_as_scenario_exits_2_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    binary = tmp_path / "blob.toml"
    binary.write_bytes(bytes(range(256)))
    assert bench_rc(["run", str(binary), "--no-record"]) == 2
    assert str(binary) in capsys.readouterr().err
    assert bench_rc(["run", str(tmp_path), "--no-record"]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and "not a file" in err


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("disturbances.fan.direction_ned=[0,0,0]", "disturbances.fan"),
        ("disturbances.fan.start_s=5", "disturbances.fan"),  # one_of_everything's fan stops at 3 s
        ("description=[1,", "description"),
        ("rates.controller_hz={", "rates.controller_hz"),
        ('description="unterminated', "description"),
        # each override in range, but the vehicle cannot lift itself (max thrust 48 N < its weight)
        ("vehicle.mass_kg=10", "vehicle"),
    ],
)
def test_a_bad_override_exits_2_naming_the_key(
    override: str, key: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert bench_rc(["run", "one_of_everything", "--set", override, *SHORT]) == 2
    assert f"key '{key}'" in capsys.readouterr().err


def test_a_bare_word_override_is_still_a_string(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_rc(["run", "hover_smoke", "--set", "description=a bare word, with a comma", *SHORT]) == 0


def test_an_unknown_controller_names_the_flag_or_the_file_and_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert bench_rc(["run", "hover_smoke", "--controller", "nosuch", *SHORT]) == 2
    assert "--controller: unknown controller 'nosuch'" in capsys.readouterr().err
    doc = tmp_path / "mine.toml"
    doc.write_text('name = "mine"\ndescription = "d"\nduration_s = 1\ncontroller = "nosuch"\n')
    assert bench_rc(["run", str(doc), *SHORT]) == 2
    assert f"{doc}: key 'controller': unknown controller 'nosuch'" in capsys.readouterr().err
    doc.write_text('name = "mine"\ndescription = "d"\nduration_s = 1\ncontrollers = ["pid", "nosuch"]\n')
    assert bench_rc(["compare", str(doc), "--out", str(tmp_path / "c")]) == 2
    assert f"{doc}: key 'controllers'" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0", "soon"])
def test_a_timeout_that_would_disable_the_watchdog_is_refused(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert bench_rc(["up", "hover_smoke", "--watchdog-s", value]) == 2
    assert "--watchdog-s" in capsys.readouterr().err
    assert bench_rc(["node", "plant", "--scenario", "hover_smoke", "--watchdog-s", value]) == 2
    assert "--watchdog-s" in capsys.readouterr().err
    with pytest.raises(ValueError, match="watchdog_s"):
        PlantNodeConfig(watchdog_s=float(value) if value != "soon" else math.nan)


@pytest.mark.parametrize("argv", [["up", "hover_smoke"], ["node", "controller", "--scenario", "hover_smoke"]])
def test_a_bad_vehicle_name_is_a_usage_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_rc([*argv, "--vehicle", "Bad/*"]) == 2
    assert "invalid vehicle name 'Bad/*'" in capsys.readouterr().err


def test_a_node_given_a_bad_scenario_exits_2_without_a_traceback() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "nodes.recorder", "--scenario", "hover_smoke", "--out", "/tmp/x",
         "--set", "rates.controler_hz=1"],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "rates.controler_hz" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.realtime
def test_the_plant_node_exits_1_after_a_watchdog_outcome(free_port: Callable[[], int]) -> None:
    # no controller at all: the real-time watchdog trips, the failsafe flies its grace period, exit 1
    r = subprocess.run(
        [sys.executable, "-m", "bench.cli", "node", "plant", "--scenario", "hover_smoke",
         "--mode", "realtime", "--autostart", "--peers", "", "--watchdog-s", "0.05", "--no-truth",
         "--zenoh", str(free_port())],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert "exit: watchdog" in r.stdout, r.stdout + r.stderr
    assert r.returncode == 1


# ----------------------------------------------------------------------------- properties
def _shipped() -> list[Path]:
    return sorted(
        p for p in SCENARIO_DIR.glob("*.toml") if tomllib.loads(p.read_text()).get("target", "sim") == "sim"
    )


KEYS = [r.key for r in describe(Scenario)]
SHIPPED = _shipped()
#: What a message naming the offending input looks like: a scenario key, or a flag.
NAMES_INPUT = re.compile(r"key '[^']*'|argument --|--set|--controller")

toml_values = st.one_of(
    st.integers(-(10**20), 10**20).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "inf", "-inf", "true", "false", "[]", "{}", "[1,2,3]", "[0,0,0]", "1e300"]),
    st.text(max_size=12).map(lambda s: '"' + s.replace("\\", "").replace('"', "") + '"'),
    st.text(max_size=12),
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), max_size=4).map(
        lambda v: "[" + ",".join(map(repr, v)) + "]"
    ),
)
set_keys = st.one_of(
    st.sampled_from(KEYS), st.text(min_size=0, max_size=12), st.sampled_from(KEYS).map(lambda k: k + "x")
)


def _run_cleanly(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    rc = bench_rc(argv)  # any exception other than SystemExit fails the property: a traceback
    err = capsys.readouterr().err
    event(f"exit {rc}")
    assert rc in (0, 1, 2), (argv, rc, err)
    if rc == 2:
        assert NAMES_INPUT.search(err), (argv, err)
        assert "Traceback" not in err


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    scenario=st.sampled_from([p.stem for p in SHIPPED]),
    sets=st.lists(st.tuples(set_keys, toml_values), max_size=3),
)
def test_any_set_string_runs_or_exits_2_naming_a_key(
    scenario: str, sets: list[tuple[str, str]], capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", scenario]
    for k, v in sets:
        argv += ["--set", f"{k}={v}"]
    _run_cleanly([*argv, *SHORT], capsys)


def _mutations(text: str) -> st.SearchStrategy[str]:
    lines = text.splitlines() or [""]

    def drop(i: int) -> str:
        return "\n".join(lines[:i] + lines[i + 1 :])

    def dup(i: int) -> str:
        return "\n".join(lines[: i + 1] + lines[i:])

    def revalue(i: int, v: str) -> str:
        line = lines[i]
        new = line.split("=", 1)[0] + "= " + v if "=" in line else line + v
        return "\n".join(lines[:i] + [new] + lines[i + 1 :])

    idx = st.integers(0, max(len(lines) - 1, 0))
    return st.one_of(
        idx.map(drop),
        idx.map(dup),
        st.tuples(idx, toml_values).map(lambda a: revalue(*a)),
        st.integers(0, len(text)).map(lambda n: text[:n]),
        st.tuples(st.integers(0, len(text)), st.text(max_size=8)).map(
            lambda a: text[: a[0]] + a[1] + text[a[0] :]
        ),
    )


def _insert(text: str, at: int, extra: str) -> str:
    return text[:at] + extra + text[at:]


@st.composite
def scenario_documents(draw: Any) -> str:
    path = draw(st.sampled_from(SHIPPED))
    text = path.read_text()
    for _ in range(draw(st.integers(1, 3))):
        text = draw(_mutations(text))
    return str(text)


@pytest.fixture
def doc_path(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    yield tmp_path_factory.mktemp("docs") / "fuzzed.toml"


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=scenario_documents())
def test_any_scenario_document_runs_or_exits_2_naming_file_and_key(
    doc: str, doc_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc_path.write_text(doc, encoding="utf-8", errors="surrogatepass")
    _run_cleanly(["run", str(doc_path), *SHORT], capsys)
