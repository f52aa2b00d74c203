"""Run every `./bench.sh` command line of the README as written, and say which exits 0.

    python tools/readme_commands.py            # all of them (about 3 minutes on 2 cores)
    python tools/readme_commands.py --list     # what would run, and how

Run from anywhere: each command runs in a fresh temporary directory (the README's relative paths,
`runs/...` and `certs`, land there; `examples/` is linked in), as root inside a private network
namespace (`unshare -n`) so the README's fixed ports never meet another process's. Where the README
allows it, flights are shortened with `--set duration_s=2` (the README says every scenario key
takes `--set`). Long-running commands (router, serve, link, view) are started, checked to be serving, and
stopped with the signal a user would send (Ctrl-C or SIGTERM); they must then exit 0. One line
needs a second host and is reported as such (tests/test_multihost_netns.py flies it between two
namespaces). Exit status 0 iff every runnable line passed.
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "duration_s=2"]
#: Sub-commands whose flights may be shortened.
FLIGHTS = ("run", "up", "compare", "campaign", "submit")


@dataclass
class Line:
    number: int
    argv: list[str]  # after ./bench.sh
    how: str = "as written"
    server_ready: str | None = None  # "port:N" or "text:..." for long-running commands
    stop_signal: int = signal.SIGTERM
    needs: list[str] | None = None  # a server this line needs running (argv)
    skip: str | None = None


def readme_lines(readme: Path = ROOT / "README.md") -> list[Line]:
    """Every `./bench.sh ...` line inside the README's code blocks, with how it is run."""
    out: list[Line] = []
    in_code = False
    for n, raw in enumerate(readme.read_text().splitlines(), 1):
        if raw.startswith("```"):
            in_code = not in_code
            continue
        if not in_code or not raw.startswith("./bench.sh"):
            continue
        argv = shlex.split(raw.split("  #")[0].split(" #")[0])[1:]
        out.append(_plan(n, argv))
    return out


def _plan(n: int, argv: list[str]) -> Line:
    line = Line(n, argv)
    cmd = argv[0] if argv else "session"
    if "--connect" in argv and "--remote" in argv:
        line.skip = (
            "needs the router host of its --connect and the remote node (tests/test_multihost_netns.py)"
        )
    elif cmd in FLIGHTS and not any(a.startswith("duration_s=") for a in argv):
        line.argv = [*argv, *SHORT]
        line.how = "with --set duration_s=2"
        if cmd == "submit":  # a client of the README's `bench serve` line
            line.needs = ["serve", "--listen", argv[argv.index("--to") + 1]]
    elif cmd in ("router", "serve"):
        line.server_ready = f"port:{argv[argv.index('--listen') + 1].rpartition(':')[2]}"
    elif cmd == "link":
        line.server_ready = f"port:{argv[argv.index('--listen') + 1].rpartition(':')[2]}"
        line.needs = ["router", "--listen", argv[argv.index("--connect") + 1]]
    elif cmd == "view":
        line.server_ready = "text:viewer ("
        line.stop_signal = signal.SIGINT
    return line


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _interruptible() -> None:
    """A server is stopped with Ctrl-C as a user would: give it SIGINT's default disposition, which a
    runner started as a background job (``./.ci/run &``) would otherwise pass on ignored."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _serve(argv: list[str], ready: str, cwd: Path, timeout_s: float = 90.0) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [str(ROOT / "bench.sh"), *argv],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=_interruptible,
    )
    kind, _, what = ready.partition(":")
    t_end = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < t_end and proc.poll() is None:
        if kind == "port" and _port_open(int(what)):
            return proc
        if kind == "text":
            line = proc.stdout.readline()
            if what in line:
                return proc
        else:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"not serving within {timeout_s:g} s: {' '.join(argv)}")


def run_line(line: Line, cwd: Path) -> tuple[bool, str]:
    """(passed, detail) of one README line."""
    if line.skip:
        return True, f"skipped: {line.skip}"
    helpers = []
    try:
        if line.needs:
            helpers.append(_serve(line.needs, f"port:{line.needs[-1].rpartition(':')[2]}", cwd))
        if line.server_ready:
            proc = _serve(line.argv, line.server_ready, cwd)
            proc.send_signal(line.stop_signal)
            try:
                out = proc.communicate(timeout=60)[0]
            except subprocess.TimeoutExpired:
                proc.kill()
                return False, f"served, but still running 60 s after {signal.Signals(line.stop_signal).name}"
            return proc.returncode == 0, f"served, stopped, rc {proc.returncode}" + _tail(
                out, proc.returncode
            )
        r = subprocess.run(
            [str(ROOT / "bench.sh"), *line.argv], cwd=cwd, capture_output=True, text=True, timeout=900
        )
        return r.returncode == 0, f"rc {r.returncode}" + _tail(r.stdout + r.stderr, r.returncode)
    finally:
        for h in helpers:
            h.send_signal(signal.SIGTERM)
            h.communicate(timeout=30)


def _tail(text: str, rc: int | None) -> str:
    return "" if rc == 0 else "\n    " + "\n    ".join(text.strip().splitlines()[-8:])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--list", action="store_true", help="print the plan only")
    ap.add_argument("--in-netns", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    lines = readme_lines()
    if args.list:
        for ln in lines:
            print(f"README:{ln.number:<4d} {' '.join(ln.argv) or '(session)':90s} {ln.skip or ln.how}")
        return 0
    if os.geteuid() == 0 and not args.in_netns and shutil.which("unshare"):
        inner = f"ip link set lo up && exec {shlex.quote(sys.executable)} {shlex.quote(__file__)} --in-netns"
        return subprocess.call(["unshare", "-n", "sh", "-c", inner])
    failed = 0
    with tempfile.TemporaryDirectory(prefix="bench-readme-") as tmp:
        cwd = Path(tmp)
        (cwd / "examples").symlink_to(ROOT / "examples")
        for ln in lines:
            t0 = time.monotonic()
            ok, detail = run_line(ln, cwd)
            failed += not ok
            status = "ok  " if ok else "FAIL"
            shown = " ".join(ln.argv) or "(the default session)"
            print(
                f"[{status}] README:{ln.number} {shown} ({time.monotonic() - t0:.1f} s; {detail})", flush=True
            )
    print(f"{len(lines) - failed} of {len(lines)} README command lines passed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["readme_lines", "run_line"]
