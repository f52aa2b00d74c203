"""A user's own controller, written outside the repository, flown by every command (docs/plugins.md).

The PD below lives in a temporary directory, is named ``pd.py:Pd`` relative to the working
directory, and is also installed as an entry point of a tiny distribution (a ``dist-info`` on the
path). It is not batched, so a campaign steps one instance per vehicle.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bench.cli import main
from controller import registry
from controller.cascade import UnsupportedCapabilityError
from controller.interface import Capability, Command, Measurement, NominalModel, Reference
from controller.plugins import ControllerOutputError, PluginError, PluginLaw, declaration
from controller.registry import make_controller, resolve
from scenarios.model import load_scenario
from sides.runner import run

ROOT = Path(__file__).resolve().parents[1]

PD = textwrap.dedent(
    '''
    """A user's PD, 40 lines, against controller/interface.py only."""
    from dataclasses import dataclass

    import numpy as np

    from controller.interface import Capability, Command
    from specs import check_ranges, param


    @dataclass(frozen=True)
    class PdGains:
        kp: float = param(1.0, doc="position P", unit="1/s^2", min=0, tune=(0.3, 3.0))
        kd: float = param(1.6, doc="velocity D", unit="1/s", min=0, tune=(0.5, 5.0))
        kp_att: float = param(64.0, doc="attitude P", unit="1/s^2", min=0)
        kd_att: float = param(14.0, doc="attitude D", unit="1/s", min=0)

        def __post_init__(self):
            check_ranges(self)


    class Pd:
        """Position PD -> tilt, attitude PD -> torques."""

        name = "userpd"
        supports = {"torque_thrust", Capability.ATTITUDE_ONLY}
        gains_type = PdGains
        batched = BATCHED

        def __init__(self, nominal, capability, gains, n):
            self.nom, self.cap, self.g, self.n = nominal, capability, gains, n

        def reset(self, t_s, m):
            self.last = np.array(m.position_ned_m, dtype=float)
            self.vel = np.zeros((self.n, 3))

        def step(self, t_s, dt_s, m, r):
            g, nom = self.g, self.nom
            pos = np.asarray(m.position_ned_m, dtype=float)
            raw = (pos - self.last) / dt_s
            self.vel = np.where(np.isfinite(raw), self.vel + 0.1 * (raw - self.vel), self.vel)
            self.last = pos
            if self.cap is Capability.ATTITUDE_ONLY:
                sp, thrust = np.broadcast_to(r.euler_rad, (self.n, 3)), np.full(self.n, np.nan)
            else:
                e_p, e_v = r.position_ned_m - pos, r.velocity_ned_m_s - self.vel
                a = r.acceleration_ned_m_s2 + g.kp * e_p + g.kd * e_v
                lift = nom.gravity_m_s2 - a[:, 2]
                psi = np.broadcast_to(r.euler_rad, (self.n, 3))[:, 2]
                tilt = np.clip(np.stack([a[:, 1], -a[:, 0]], 1) / lift[:, None], -0.5, 0.5)
                sp = np.column_stack([tilt, psi])
                thrust = nom.mass_kg * lift
            e = (sp - m.euler_rad + np.pi) % (2 * np.pi) - np.pi
            tau = np.asarray(nom.inertia_kg_m2) * (g.kp_att * e - g.kd_att * np.asarray(m.body_rates_rad_s))
            nan = np.full((self.n, 3), np.nan)
            return Command(thrust, tau, nan, np.full(self.n, np.nan), np.array(sp, dtype=float))
    '''
)


def _write_pd(directory: Path, *, batched: bool = False, name: str = "pd.py") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / name
    path.write_text(PD.replace("BATCHED", str(batched)))
    return path


@pytest.fixture(autouse=True)
def _fresh_registry(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test loads its own pd.py: the registry forgets the plug-ins of the tests before
    (one process refuses two files under one label)."""
    monkeypatch.setattr(registry, "_LOADED", {})


@pytest.fixture
def user_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A user's working directory outside the repository, holding pd.py."""
    d = tmp_path / "my_controllers"
    _write_pd(d)
    monkeypatch.chdir(d)
    return d


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, dict]:  # type: ignore[type-arg]
    rc = main(argv)
    return rc, json.loads(capsys.readouterr().out)


def _bench(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bench.cli", *argv],
        cwd=cwd,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        capture_output=True,
        text=True,
        timeout=300,
    )


SHORT = ["--set", "duration_s=3"]


@pytest.mark.sockets
@pytest.mark.slow
def test_a_file_plugin_flies_run_up_compare_and_campaign_with_identical_metrics_in_run_and_up(
    user_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, ran = _json(
        capsys, ["run", "hover_smoke", "--controller", "pd.py:Pd", *SHORT, "--no-record", "--json"]
    )
    assert rc == 0 and ran["controller"] == "userpd" and ran["exit_reason"] == "completed"
    assert ran["metrics"]["z"]["rmse"] < 0.8  # climbing 1 m in 3 s

    up = _bench(["up", "hover_smoke", "--controller", "pd.py:Pd", *SHORT, "--out", "up", "--json"], user_dir)
    assert up.returncode == 0, up.stderr[-2000:]
    flown = json.loads(up.stdout.strip().splitlines()[-1])
    assert flown["controller"] == "userpd" and flown["exit_reason"] == "completed"
    assert flown["metrics"] == ran["metrics"]  # the controller process loaded the same law, bit for bit

    rc, cmp = _json(
        capsys, ["compare", "hover_smoke", "--controllers", "pid,pd.py:Pd", *SHORT, "--out", "cmp", "--json"]
    )
    assert rc == 0
    assert [r["controller"] for r in cmp["runs"]] == ["pid", "userpd"]
    assert cmp["runs"][1]["metrics"] == ran["metrics"]
    assert (user_dir / "cmp" / "userpd").is_dir()

    rc, camp = _json(
        capsys,
        ["campaign", "hover_smoke", "--controller", "pd.py:Pd", "--samples", "8", "--vary", "params", *SHORT,
         "--no-progress", "--json"],
    )  # fmt: skip
    assert rc == 0 and camp["completed"] == 8 and camp["stepping"] == "per vehicle"


def test_a_law_that_is_not_batched_steps_each_vehicle_as_the_batched_law_does(tmp_path: Path) -> None:
    per = resolve(f"{_write_pd(tmp_path / 'a')}:Pd")
    assert not per.batched
    sc = load_scenario("hover_smoke", ["duration_s=2"])
    one = run(sc, per.name, n=6, vary="params", record=False)
    # the same law declared batched (its numpy code handles N rows) under another label
    text = _write_pd(tmp_path / "b", batched=True).read_text().replace('"userpd"', '"userpd_batched"')
    (tmp_path / "b" / "pd.py").write_text(text)
    batched = resolve(f"{tmp_path / 'b' / 'pd.py'}:Pd")
    assert batched.batched
    many = run(sc, batched.name, n=6, vary="params", record=False)
    for k in one.metrics:
        np.testing.assert_allclose(one.metrics[k], many.metrics[k], rtol=1e-12, atol=1e-12, equal_nan=True)
    assert len(set(np.round(one.metrics["ise"].sum(axis=1), 9))) == 6  # six vehicles, not one copied


def _install_entry_point(site: Path, pd_dir_name: str = "userpd_pkg") -> None:
    """A tiny installed distribution: a package and its dist-info with one entry point."""
    pkg = site / pd_dir_name
    _write_pd(pkg, name="__init__.py")
    (pkg / "__init__.py").write_text((pkg / "__init__.py").read_text().replace('"userpd"', '"ignored"'))
    info = site / "userpd_pkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: userpd-pkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[multirotor_bench.controllers]\nep_pd = {pd_dir_name}:Pd\n")


@pytest.mark.sockets
@pytest.mark.slow
def test_an_installed_entry_point_is_listed_and_flies_run_and_up_alike(tmp_path: Path) -> None:
    site = tmp_path / "site"
    _install_entry_point(site)
    env = {"PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    listed = _bench(["controllers", "--json"], tmp_path, env)
    assert listed.returncode == 0, listed.stderr
    row = next(r for r in json.loads(listed.stdout) if r["name"] == "ep_pd")  # the entry point's name
    assert "entry point ep_pd = userpd_pkg:Pd (userpd-pkg 0.1)" == row["origin"]
    assert row["supports"] == ["attitude_only", "torque_thrust"] and row["batched"] is False

    ran = _bench(
        ["run", "hover_smoke", "--controller", "ep_pd", *SHORT, "--no-record", "--json"], tmp_path, env
    )
    assert ran.returncode == 0, ran.stderr
    up = _bench(
        ["up", "hover_smoke", "--controller", "ep_pd", *SHORT, "--out", "up", "--json"], tmp_path, env
    )
    assert up.returncode == 0, up.stderr[-2000:]
    assert json.loads(up.stdout.strip().splitlines()[-1])["metrics"] == json.loads(ran.stdout)["metrics"]
    cmp = _bench(
        ["compare", "hover_smoke", "--controllers", "pid,ep_pd", *SHORT, "--out", "cmp", "--json"],
        tmp_path,
        env,
    )
    assert cmp.returncode == 0, cmp.stderr
    assert json.loads(cmp.stdout)["runs"][1]["metrics"] == json.loads(ran.stdout)["metrics"]
    camp = _bench(
        ["campaign", "hover_smoke", "--controller", "ep_pd", "--samples", "8", "--vary", "params", *SHORT,
         "--no-progress", "--json"],
        tmp_path, env,
    )  # fmt: skip
    assert camp.returncode == 0, camp.stderr
    assert json.loads(camp.stdout)["completed"] == 8 and json.loads(camp.stdout)["stepping"] == "per vehicle"


def test_gains_come_from_a_file_and_from_set_and_are_checked_by_the_law(
    user_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["run", "hover_smoke", "--controller", "pd.py:Pd", *SHORT, "--no-record", "--json"]
    _, d0 = _json(capsys, base)
    (user_dir / "stiff.toml").write_text("kp = 2.0\nkd = 2.6\n")
    _, d1 = _json(capsys, [*base, "--gains", "stiff.toml"])
    _, d2 = _json(capsys, [*base, "--set", "gains.kp=2.0", "--set", "gains.kd=2.6"])
    assert d1["metrics"] == d2["metrics"] != d0["metrics"]
    _, d3 = _json(capsys, [*base, "--gains", "stiff.toml", "--set", "gains.kp=1.0", "--set", "gains.kd=1.6"])
    assert d3["metrics"] == d0["metrics"]  # --set wins over --gains

    (user_dir / "typo.toml").write_text("kpp = 2.0\n")
    assert main([*base, "--gains", "typo.toml"]) == 2
    err = capsys.readouterr().err
    assert "--gains typo.toml" in err and "'gains.kpp'" in err and "no such gain" in err
    assert main([*base, "--set", "gains.kp=-1"]) == 2
    assert "PdGains.kp=-1.0" in capsys.readouterr().err
    assert main([*base, "--set", "gains.kp=[1, 2]"]) == 2
    assert "expected a number" in capsys.readouterr().err
    assert main([*base, "--gains", "missing.toml"]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_a_target_the_law_cannot_fly_is_refused_with_exit_2(
    user_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["run", "takeoff_hover_land", "--controller", "pd.py:Pd"]) == 2
    err = capsys.readouterr().err
    assert "userpd produces attitude_only, torque_thrust" in err and "needs rates_thrust" in err
    r = _bench(
        ["up", "takeoff_hover_land", "--target", "flight", "--emulate", "--controller", "pd.py:Pd"], user_dir
    )
    assert r.returncode == 2 and "needs rates_thrust" in r.stderr and "Traceback" not in r.stderr
    # the rig (attitude only) it can fly
    assert main(["run", "seed_5_1_2_rig_case1", "--controller", "pd.py:Pd", "--no-record"]) == 0


@pytest.mark.parametrize(
    ("source", "message"),
    [
        ("raise RuntimeError('boom')", "importing it raised RuntimeError: boom"),
        ("class Pd:\n    pass", "no reset() method"),
        (
            PD.replace('supports = {"torque_thrust", Capability.ATTITUDE_ONLY}', 'supports = {"warp"}'),
            "'warp'",
        ),
        (PD.replace("gains_type = PdGains", "gains_type = dict"), "gains_type must be a dataclass"),
        (PD.replace('name = "userpd"', 'name = "pid"'), "is a built-in law's"),
        (PD.replace('name = "userpd"', 'name = "Bad Name"'), "must be 1-40 characters"),
        (PD.replace("tune=(0.3, 3.0)", "tune=(2.0, 3.0)"), "outside its tune range"),
    ],
)
def test_a_broken_plugin_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], source: str, message: str
) -> None:
    (tmp_path / "bad.py").write_text(source.replace("BATCHED", "False"))
    spec = f"{tmp_path / 'bad.py'}:Pd"
    assert main(["run", "hover_smoke", "--controller", spec, "--no-record"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1
    assert main(["run", "hover_smoke", "--controller", f"{tmp_path / 'none.py'}:Pd"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["run", "hover_smoke", "--controller", f"{tmp_path / 'bad.py'}:Other"]) == 2


def test_the_controller_node_refuses_a_plugin_it_cannot_load_in_one_line(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "nodes.controller", "--scenario", "hover_smoke", "--controller", "nope.py:Pd"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_tune_searches_the_knobs_a_plugin_declares_and_writes_a_gains_file(
    user_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["tune", "--only", "pd.py:Pd", "--budget", "3", "--out", "tuned.toml"]) == 0
    text = (user_dir / "tuned.toml").read_text()
    knobs = dict(line.split(" = ") for line in text.splitlines() if not line.startswith("#"))
    assert set(knobs) == {"kp", "kd"}
    assert 0.3 <= float(knobs["kp"]) <= 3.0 and 0.5 <= float(knobs["kd"]) <= 5.0
    capsys.readouterr()
    assert (
        main(
            ["run", "hover_smoke", "--controller", "pd.py:Pd", "--gains", "tuned.toml", *SHORT, "--no-record"]
        )
        == 0
    )
    assert main(["tune", "--only", "pid"]) == 2  # PX4 defaults, not tuned
    assert "not tuned" in capsys.readouterr().err
    # gains are tuned for one target, one it can fly (pd.py flies no rates + thrust)
    assert main(["tune", "--only", "pd.py:Pd", "--target", "flight"]) == 2
    assert "does not fly the flight target's rates_thrust" in capsys.readouterr().err
    assert main(["tune", "--only", "pd.py:Pd", "--target", "sim", "--target", "rig"]) == 2
    assert "name one --target" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the output guard
class _Wild:
    """A law whose commands are whatever the test sets."""

    supports = frozenset({Capability.TORQUE_THRUST, Capability.RATES_THRUST, Capability.ATTITUDE_ONLY})
    out: dict[str, np.ndarray] = {}

    def __init__(self, nominal: NominalModel, capability: Capability, gains: object, n: int) -> None:
        self.n = n

    def reset(self, t_s: float, m: Measurement) -> None:
        pass

    def step(self, t_s: float, dt_s: float, m: Measurement, r: Reference) -> object:
        n = self.n
        nan = np.full((n, 3), np.nan)
        o = self.out
        return Command(
            o.get("thrust", np.full(n, 17.0)), o.get("torque", np.zeros((n, 3))), o.get("rates", nan),
            o.get("tnorm", np.full(n, 0.5)), nan,
        )  # fmt: skip


def _wild(capability: Capability, n: int = 2, **out: np.ndarray) -> tuple[PluginLaw, Command]:
    from dataclasses import make_dataclass

    cls = type("Wild", (_Wild,), {"gains_type": make_dataclass("G", []), "out": out, "batched": True})
    law = PluginLaw(declaration(cls, "test", "test"), NominalModel(), capability, n=n)
    m = Measurement(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)))
    z = np.zeros((1, 3))
    r = Reference(z, z, z, np.array([[0.1, 0.2, 0.3]]), z, z)
    law.reset(0.0, m)
    return law, law.step(0.0, 0.002, m, r)


def test_the_guard_clips_commands_to_the_limits_every_law_obeys() -> None:
    law, c = _wild(
        Capability.TORQUE_THRUST, thrust=np.array([1e6, -5.0]), torque=np.array([[1e3, -1e3, 0.1]] * 2)
    )
    b = law._bounds
    assert c.thrust_n.tolist() == [b.thrust_max_n, 0.0]
    assert c.torque_nm[0].tolist() == [b.torque_max_nm[0], -b.torque_max_nm[1], 0.1]
    law, c = _wild(Capability.RATES_THRUST, rates=np.full((2, 3), 99.0), tnorm=np.array([3.0, -1.0]))
    assert np.all(c.rates_sp_rad_s == law._bounds.rates_max_rad_s) and c.thrust_normalized.tolist() == [
        1.0,
        0.0,
    ]
    law, c = _wild(Capability.ATTITUDE_ONLY, thrust=np.array([0.0, 1e6]))
    assert c.thrust_n.tolist() == [law._bounds.held_thrust_n] * 2  # the rig's thrust is held
    assert c.euler_sp_rad.tolist() == [[0.1, 0.2, 0.3]] * 2  # its set-point is the reference


def test_a_non_finite_command_gets_the_built_in_laws_safe_reaction_for_that_vehicle_only() -> None:
    law, c = _wild(Capability.TORQUE_THRUST, torque=np.array([[np.nan, 0, 0], [0.01, 0, 0]]))
    assert law.safe_reactions == 1
    assert c.thrust_n[0] == pytest.approx(law._bounds.hover_thrust_n) and c.torque_nm[0].tolist() == [0, 0, 0]
    assert c.torque_nm[1].tolist() == [0.01, 0, 0] and c.thrust_n[1] == 17.0
    law, c = _wild(Capability.RATES_THRUST, rates=np.array([[np.inf, 0, 0], [0, 0, 0]]))
    assert (
        c.rates_sp_rad_s[0].tolist() == [0, 0, 0] and c.thrust_normalized[0] == law._bounds.hover_normalized
    )


def test_a_command_of_the_wrong_shape_or_a_capability_it_lacks_is_an_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(ControllerOutputError, match=r"torque_nm of shape \(3,\)"):
        _wild(Capability.TORQUE_THRUST, torque=np.zeros(3))
    with pytest.raises(UnsupportedCapabilityError, match="needs rates_thrust"):
        make_controller(f"{_write_pd(tmp_path)}:Pd", NominalModel(), Capability.RATES_THRUST)


def test_declaration_errors_name_the_class_and_the_attribute() -> None:
    with pytest.raises(PluginError, match="supports must be a set"):
        declaration(
            type("X", (), {"reset": lambda s: 0, "step": lambda s: 0, "supports": "torque_thrust"}), "t", "t"
        )


@pytest.mark.sockets
@pytest.mark.slow
@pytest.mark.realtime
def test_a_file_plugin_flies_the_emulated_rig_through_bench_up(user_dir: Path) -> None:
    r = _bench(
        # about the plug-in on the rig path, not the deadline: a 1 s watchdog rides out a loaded CI host
        ["up", "seed_5_1_2_rig_case1", "--target", "rig", "--emulate", "--controller", "pd.py:Pd",
         "--no-recorder", "--out", "rig", "--json", "--watchdog-s", "1"],
        user_dir,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    flown = json.loads(r.stdout.strip().splitlines()[-1])
    assert flown["controller"] == "userpd" and flown["exit_reason"] == "completed"
    assert flown["metrics"]["phi"]["rmse"] < 0.1
