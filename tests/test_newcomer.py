"""What a new user meets first: the README commands as written, the CLI words, tracked files left alone."""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from signals import interruptible
from test_up_rig import children, cmdline

from bench import doctor
from bench.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def test_campaign_runs_as_the_readme_writes_it_with_its_progress_bar(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # README: ./bench.sh campaign seed_4_1_1_case1 --samples 1000 --vary ic (shorter here; no --no-progress)
    assert (
        main(["campaign", "seed_4_1_1_case1", "--samples", "16", "--vary", "ic", "--set", "duration_s=1"])
        == 0
    )
    out = capsys.readouterr().out
    assert "16 completed" in out


def test_doctor_checks_every_declared_runtime_dependency(monkeypatch: pytest.MonkeyPatch) -> None:
    c = doctor.check_dependencies()
    assert c.ok, c.detail
    for dist in ("eclipse-zenoh", "tqdm", "pyarrow", "cryptography", "rerun-sdk", "mavsdk"):
        assert dist in c.detail
    monkeypatch.setattr(
        importlib.metadata, "requires", lambda _d: ["numpy>=999", "no-such-dist>=1", "pytest; extra == 'dev'"]
    )
    c = doctor.check_dependencies()
    assert not c.ok
    assert "numpy" in c.detail and "does not meet >=999" in c.detail and "no-such-dist missing" in c.detail
    assert "pytest" not in c.detail  # a dev extra is not a runtime dependency


def test_bench_sh_resolves_relative_paths_against_the_callers_directory(tmp_path: Path) -> None:
    shutil.copy(ROOT / "scenarios" / "shipped" / "hover_smoke.toml", tmp_path / "mine.toml")
    r = subprocess.run(
        [str(ROOT / "bench.sh"), "run", "mine.toml", "--set", "duration_s=0.5", "--out", "relout"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "relout" / "run.rrd").exists()
    assert not (ROOT / "relout").exists()


def test_tune_leaves_the_tracked_gains_alone_unless_asked_to_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import bench.tune

    tracked = ROOT / "controller" / "tuned_gains.toml"
    before = tracked.read_bytes()
    monkeypatch.chdir(tmp_path)
    assert main(["tune", "--only", "ibsmc", "--budget", "2"]) == 0
    assert tracked.read_bytes() == before
    written = (tmp_path / "runs" / "tune" / "tuned_gains.toml").read_text()
    # the whole table, the others as stored, every target's section
    for section in ("[sim.ibsmc]", "[sim.rbssmc]", "[rig.ranftsmc]"):
        assert section in written
    assert "unchanged (apply with `bench tune --write`)" in capsys.readouterr().out
    # --write: a copy stands in for the tracked file; a 2-run search never beats the stored 48-run one
    copy = tmp_path / "tracked.toml"
    copy.write_bytes(before)
    monkeypatch.setattr(bench.tune, "TUNED_PATH", copy)
    assert main(["tune", "--only", "ibsmc", "--budget", "2", "--write"]) == 0
    out = capsys.readouterr().out
    assert "ibsmc: kept the stored knobs" in out
    stored = re.search(r"\[sim\.ibsmc\]\n(.*?)\n\n", copy.read_text(), re.S)
    assert stored is not None and "budget = 48" in stored.group(1)


def test_the_terminal_says_units_and_short_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "hover_smoke", "--set", "duration_s=0.5", "--no-record"]) == 0
    out = capsys.readouterr().out
    assert "m; m^2 s; thrust [N]" in out and "rad; rad^2 s; torque [N m]" in out
    assert main(["bounds"]) == 0
    out = capsys.readouterr().out
    assert not re.search(r"\d\.\d{6,}", out), out  # no 16-digit floats
    assert "seconds, per axis phi / theta / psi" in out


def test_help_texts_say_what_a_flag_does_and_its_real_default() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices  # type: ignore[union-attr]
    assert "repeatable" in sub["run"].format_help() and "TOML" in sub["up"].format_help()
    assert "runs/<scenario>-compare" in sub["compare"].format_help()
    assert "(default: seed)" in sub["campaign"].format_help()
    for cmd in ("run", "up", "controllers", "scenarios", "bounds", "session"):
        help_text = sub[cmd].format_help()
        assert re.search(r"--json\s+\S", help_text), f"bench {cmd}: --json has no help"
    r = subprocess.run(
        [sys.executable, "-m", "bench.cli", "node", "controller", "-h"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0 and r.stdout.startswith("usage: bench node controller")


def test_view_of_a_directory_without_a_recording_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["view", str(tmp_path), "--mode", "none"]) == 2
    err = capsys.readouterr().err
    assert "no .rrd recording" in err and "Traceback" not in err and err.count("\n") == 1


@pytest.mark.sockets
def test_bench_up_ends_without_a_note_about_nodes_that_already_stopped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["up", "hover_smoke", "--set", "duration_s=1", "--controller", "pid", "--out", str(tmp_path)])
    assert rc == 0
    captured = capsys.readouterr()
    assert "nobody listening" not in captured.out + captured.err


def _descendants(pid: int) -> list[int]:
    out, stack = [], [pid]
    while stack:
        for kid in children(stack.pop()):
            out.append(kid)
            stack.append(kid)
    return out


@pytest.mark.sockets
@pytest.mark.slow
@pytest.mark.realtime
def test_ctrl_c_on_bench_up_with_the_live_view_stops_every_child_and_closes_the_recording(
    tmp_path: Path,
) -> None:
    argv = [sys.executable, "-m", "bench.cli", "up", "hover_smoke", "--realtime", "--view", "web",
            "--set", "duration_s=60", "--controller", "pid", "--out", str(tmp_path)]  # fmt: skip
    proc = subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=interruptible
    )
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if "live view:" in line:
                break
        kids = _descendants(proc.pid)
        assert any("rerun" in cmdline(k) for k in kids)  # the viewer, in its own session
        proc.send_signal(signal.SIGINT)
        rest = proc.communicate(timeout=60)[0]  # a guard against a hang, not a speed claim
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "interrupted" in rest
    assert [k for k in kids if Path(f"/proc/{k}").exists() and "zombie" not in _status(k)] == []
    assert (tmp_path / "recorder" / "recorder_summary.json").exists()  # closed, not cut off
    assert "interrupted: the recording is closed" in (tmp_path / "logs" / "recorder.log").read_text()


def _status(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().lower()
    except OSError:
        return "zombie"


@pytest.mark.sockets
def test_after_a_run_with_the_live_view_bench_up_says_how_to_look_at_it_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["up", "hover_smoke", "--view", "web", "--set", "duration_s=0.5", "--controller", "pid",
            "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    assert f"look at it again with `bench view {tmp_path / 'recorder'}`" in capsys.readouterr().out


def test_an_internal_error_is_exit_3_never_the_bad_run_code(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import bench.commands

    def broken(_args: object) -> int:
        raise ModuleNotFoundError("No module named 'tqdm'")  # what a missing dependency looked like

    monkeypatch.setattr(bench.commands, "cmd_bounds", broken)
    assert main(["bounds"]) == 3
    err = capsys.readouterr().err
    assert "internal error (ModuleNotFoundError" in err and "bench doctor" in err
