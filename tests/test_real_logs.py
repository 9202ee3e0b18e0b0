"""Real rig logs (tests/data/real/README.md): the converter, and every shipped log through the loader.

The shipped logs are in tests/data/real/ (one sub-folder per source, their sha256 in its README);
more are looked for in $FURUTA_REAL_LOGS and the shared folder beside the checkout
(../shared/data/real/). The converter's tests run on an upstream-format file they write.
"""

from __future__ import annotations

import gzip
import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest

from furuta_gym.sysid.logs import load_log

REPO = Path(__file__).resolve().parent.parent
HERE = REPO / "tests" / "data" / "real"


def _converter():
    spec = importlib.util.spec_from_file_location("convert_decar_qube", HERE / "convert_decar_qube.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


conv = _converter()


def real_log_dirs() -> list[Path]:
    """Folders that may hold real logs, one sub-folder per source."""
    dirs = [Path(p) for p in os.environ.get("FURUTA_REAL_LOGS", "").split(os.pathsep) if p]
    return dirs + [HERE, REPO.parent / "shared" / "data" / "real"]


def real_logs() -> list[Path]:
    found: dict[str, Path] = {}
    for d in real_log_dirs():
        for p in sorted(d.glob("*/*.csv*")) if d.is_dir() else []:
            found.setdefault(f"{p.parent.name}/{p.name}", p)
    return list(found.values())


def _meta(path: Path) -> dict[str, str]:
    opener = gzip.open if path.suffix == ".gz" else open
    meta = {}
    with opener(path, "rt") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            key, _, value = line[1:].partition(":")
            meta[key.strip()] = value.strip()
    return meta


# ---------------------------------------------------------------------------------------- converter
def upstream_csv(n: int = 600, seed: int = 0) -> tuple[bytes, np.ndarray]:
    """An upstream-format file (their header, %.17e values) of n samples at 500 Hz, and its counts."""
    rng = np.random.default_rng(seed)
    q = 2 * math.pi / conv.COUNTS_PER_REV
    k = np.arange(n)
    counts = np.column_stack([np.round(40 * np.sin(k / 50)), np.round(10 * np.sin(k / 13 + 1))]).astype(int)
    ff = np.where(k > 200, 0.5 * np.sign(np.sin(k / 17)), 0.0)
    control = 12 * np.sin(k / 7) + rng.normal(0, 0.1, n)
    plant = np.clip(control + ff, -10, 10)
    sat = np.sign(control + ff) * (np.abs(control + ff) > 10)
    cols = [k * 0.002, 0.01 * np.sin(k / 90), 0.001 * np.sign(np.sin(k / 30)), counts[:, 0] * q, counts[:, 1] * q]
    cols += [control, ff, plant, sat]
    head = ", ".join(conv.UPSTREAM_COLUMNS)
    rows = [", ".join(f"{x:.17e}" for x in row) for row in zip(*cols)]
    return ("\n".join([head, *rows]) + "\n").encode(), np.column_stack([counts, plant])


def test_converter_keeps_counts_command_and_time(tmp_path):
    data, truth = upstream_csv()
    path = tmp_path / "x.csv.gz"
    path.write_bytes(gzip.compress(conv.convert(data, "qube_x.csv").encode(), mtime=0))
    log = load_log(path, counts_per_rev=conv.COUNTS_PER_REV)
    q = 2 * math.pi / conv.COUNTS_PER_REV
    np.testing.assert_array_equal(np.round(log.theta / q), truth[:, 0])
    np.testing.assert_array_equal(np.round(log.alpha / q), truth[:, 1])
    np.testing.assert_allclose(log.voltage, truth[:, 2], atol=5e-7)
    assert log.dt == pytest.approx(0.002) and log.name == "x"
    assert log.experiment == "closed_loop_balance" and log.meta["counts_per_rev"] == "2048"
    assert conv.CONTROLLER in log.meta["controller"]


def test_converter_is_deterministic_and_checks_its_input():
    data, _ = upstream_csv()
    assert conv.convert(data, "a.csv") == conv.convert(data, "a.csv")
    assert conv.blob_id(b"hello\n") == "ce013625030ba8dba906f756967f9e9ca394464a"  # git hash-object
    with pytest.raises(ValueError, match="unexpected header"):
        conv.convert(data.replace(b"feedforward", b"ff"), "a.csv")
    lines = data.decode().splitlines()
    v = lines[5].split(", ")
    v[3] = f"{float(v[3]) + 1e-3:.17e}"  # theta off the count grid
    lines[5] = ", ".join(v)
    with pytest.raises(ValueError, match="line 6: theta .* not a whole encoder count"):
        conv.convert("\n".join(lines).encode(), "a.csv")


# ---------------------------------------------------------------------------------------- the logs
#: The logs shipped in tests/data/real/decar_qube/ and their sha256 (README.md beside them).
SHIPPED = {
    "balance_434_696_394.csv.gz": "9598aa384951826316d52f1b835b798fe2578d3a0b53d790573ccb1922a6c6a7",
    "balance_610_277_801.csv.gz": "0c5e95b255922fc44d7167d39dd4ba8cabbc444b9c4f91caee32c50899fd9cff",
    "balance_317_133_447.csv.gz": "efd733fb0693ac0e2aadff9ed891e838bb0cea5ef0157dd0c64a2cce5fd6ecdd",
}


def test_shipped_real_logs_are_the_converted_upstream_files():
    import hashlib

    for name, digest in SHIPPED.items():
        path = HERE / "decar_qube" / name
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest, f"{path} is not the converted upstream file"


def test_every_real_log_loads_and_is_sane():
    paths = real_logs()
    shipped = {p.name for p in paths if p.parent == HERE / "decar_qube"}
    assert shipped >= set(SHIPPED), f"shipped real logs missing from {HERE / 'decar_qube'}: {set(SHIPPED) - shipped}"
    for path in paths:
        meta = _meta(path)
        cpr = int(meta["counts_per_rev"])
        log = load_log(path, counts_per_rev=cpr)
        assert meta.get("source"), f"{path}: no '# source:' line"
        dt = np.diff(log.t)
        assert np.ptp(dt) < 1e-6 * log.dt, f"{path}: sample period not uniform"
        if "decar_qube" in str(path):
            assert log.dt == pytest.approx(0.002, rel=1e-9) and len(log) == 10000
        q = 2 * math.pi / cpr
        for name in ("theta", "alpha"):
            c = getattr(log, name) / q
            assert np.max(np.abs(c - np.round(c))) < 1e-9, f"{path}: {name} is not whole counts"
        assert np.max(np.abs(log.voltage)) <= 10.0 + 1e-9, f"{path}: command beyond +-10 V"
        assert np.ptp(log.voltage) > 1.0, f"{path}: command does not move"
        if log.experiment == "closed_loop_balance":
            # the upstream controller stops at |theta| > pi/2 or |alpha| > pi/4
            assert np.max(np.abs(log.theta)) <= math.pi / 2 and np.max(np.abs(log.alpha)) <= math.pi / 4
            assert np.std(log.alpha) > 2 * q, f"{path}: pendulum never moves"


# ------------------------------------------------------------------------------- acceptance figure
#: The QUBE-Servo 2 identified from balance_434_696_394 and balance_610_277_801 (--skip 1 --spring
#: --deadband --delay; README.md beside the logs, reports/2026-12-22-sysid-real-logs.md);
#: balance_317_133_447 was not used for it.
DECAR_RIG = HERE / "decar_qube_rig.yaml"


@pytest.mark.slow
def test_calibrated_rig_predicts_the_held_out_real_log():
    """0.1 s ahead over every start of the held-out log (its first second, the hand release, left out):
    >= 92 % theta and >= 72 % alpha (measured 95.1 / 83.0 against a noise ceiling of 99.6 / 99.0; the fit
    with --deadband --delay)."""
    import re

    from furuta_gym.sysid.validate import validate

    held = [HERE / "decar_qube" / "balance_317_133_447.csv.gz"]
    match = re.search(r"^#   alpha_offset = (\S+)", DECAR_RIG.read_text(), re.M)
    assert match, f"{DECAR_RIG} has no alpha_offset line"
    log = load_log(held[0], counts_per_rev=2048)
    res = validate(DECAR_RIG, [log], skip=1.0, alpha_offset=float(match.group(1)))
    k, ceiling = res["median"]["kstep"][0.1], res["median"]["ceiling"][0.1]
    assert k["theta"] >= 92.0 and k["alpha"] >= 72.0, (k, ceiling)
    assert res["logs"][log.name]["starts"] > 900


#: `furuta-gym sysid ... --randomization-out` of the same fit (reports/2026-12-22-sysid-real-logs.md).
DECAR_RANDOMIZATION = HERE / "decar_qube_randomization.yaml"


def test_shipped_randomization_is_centred_on_the_calibrated_rig():
    """The randomization written with the calibrated rig carries the rig's process noise (the YAML's
    identification section) and makes an env that draws rigs around it with the arm torque on."""
    import gymnasium as gym
    import yaml

    import furuta_gym  # noqa: F401  (registers the envs)
    from furuta_gym import as_params
    from furuta_gym.sim.randomization import as_randomization

    dr = as_randomization(str(DECAR_RANDOMIZATION))
    pn = yaml.safe_load(DECAR_RIG.read_text())["identification"]["process_noise"]
    assert (dr.process_noise.rms, dr.process_noise.tau) == (pn["rms"], pn["tau"])
    assert 1e-4 < pn["rms"] < 5e-4 and 0.01 < pn["tau"] < 0.2  # measured 1.5e-4 N m, 0.035 s (report)
    rig = as_params(str(DECAR_RIG))
    env = gym.make("FurutaBalance-v0", params=str(DECAR_RIG), randomization=str(DECAR_RANDOMIZATION)).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    assert env.params != rig and env.params.drive == rig.drive and env.data.qfrc_applied[0] != 0.0
    lo, hi = dr.params["m2"].bounds
    assert lo <= env.params.m2 / rig.m2 <= hi
    amp = yaml.safe_load(DECAR_RIG.read_text())["identification"]["amplifier"]
    for k in ("deadband", "delay"):  # the rig's amplifier input drawn over the fit's 95 % interval
        assert amp[k] - 1.96 * amp[f"{k}_std"] <= getattr(env.params, k) <= amp[k] + 1.96 * amp[f"{k}_std"], k
    assert "B_alpha" not in dr.params  # on its bound in the fit: no interval to draw from
    assert dr.params["theta_rest"].low <= env.params.theta_rest <= dr.params["theta_rest"].high


def test_the_logged_controller_recomputes_the_real_command():
    """The controller each DECAR log names (`# controller: pd ...`, its references in the extra columns)
    recomputes the logged command from the logged angles to within 0.01 V RMS once its derivative filter
    has settled (0.1 s): the closed-loop replica of `sysid validate --replica` runs the rig's loop."""
    from furuta_gym.sysid import replica

    paths = [p for p in real_logs() if p.parent.name == "decar_qube"]
    assert {p.name for p in paths} >= set(SHIPPED)
    for path in paths:
        log = load_log(path, counts_per_rev=2048)
        assert set(log.extra) == {"target_theta", "target_alpha", "feedforward"}
        err = replica.controller_voltage(log, replica.controller_of(log)) - log.voltage
        assert np.sqrt(np.mean(err[50:] ** 2)) < 0.01, (path.name, np.sqrt(np.mean(err[50:] ** 2)))


def test_validate_plots_write_predicted_against_measured_pngs(tmp_path, capsys):
    """`sysid validate ... --plots DIR` writes, per log, the k-step predictions against the logged angles
    and (with --replica) the log beside its closed-loop replica, non-empty PNGs it names; a DIR that
    cannot be a directory is refused before any scoring."""
    from furuta_gym.cli import main

    log = HERE / "decar_qube" / "balance_317_133_447.csv.gz"
    out = tmp_path / "plots" / "here"
    argv = ["sysid", "validate", str(DECAR_RIG), str(log), "--counts-per-rev", "2048", "--skip", "1"]
    argv += ["--stride", "0.5", "--replica", "1", "--plots", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    pngs = sorted(out.iterdir())
    assert [p.name for p in pngs] == ["balance_317_133_447_kstep.png", "balance_317_133_447_replica.png"]
    for p in pngs:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, p
        assert str(p) in text
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(argv[:-1] + [str(blocker / "sub")]) == 2
    err = capsys.readouterr()
    assert f"plots directory {str(blocker / 'sub')!r} cannot be used" in err.err and "k-step" not in err.out


def test_replicas_with_each_logs_own_process_noise(tmp_path, capsys):
    """`--replica-noise log`: each log's replica runs with the arm torque the rig leaves unexplained on
    that log itself (`noise.estimate`, what the report's held-out rows give), recorded in the JSON; the
    default keeps PARAMS' identification section's."""
    import json
    import re

    import yaml

    from furuta_gym import as_params
    from furuta_gym.cli import main
    from furuta_gym.sysid import fit, noise
    from furuta_gym.sysid.validate import rig_values, validate

    path = HERE / "decar_qube" / "balance_317_133_447.csv.gz"
    offset = float(re.search(r"^#   alpha_offset = (\S+)", DECAR_RIG.read_text(), re.M).group(1))
    argv = ["sysid", "validate", str(DECAR_RIG), str(path), "--counts-per-rev", "2048", "--skip", "1"]
    argv += ["--stride", "0.5", "--replica", "1", "--alpha-offset", repr(offset), "--json", str(tmp_path / "v.json")]
    assert main(argv + ["--replica-noise", "log"]) == 0
    assert "replica process noise, the log's own:" in capsys.readouterr().out
    got = json.loads((tmp_path / "v.json").read_text())
    rep = got["logs"]["balance_317_133_447"]["replica"]
    rig = as_params(str(DECAR_RIG))
    log = fit.skip_start([load_log(path, counts_per_rev=2048)], 1.0)[0]
    own = noise.estimate([log], rig, rig_values(rig, offset))
    assert rep["process_noise"] == {"rms": own.rms, "tau": own.tau} and got["replica_noise"] == "log"
    fitted = yaml.safe_load(DECAR_RIG.read_text())["identification"]["process_noise"]
    assert own.rms > 1.5 * fitted["rms"]  # measured 3.1e-4 against 1.5e-4 N m (report)
    assert main(argv) == 0
    rep = json.loads((tmp_path / "v.json").read_text())["logs"]["balance_317_133_447"]["replica"]
    assert rep["process_noise"] == {"rms": fitted["rms"], "tau": fitted["tau"]}
    with pytest.raises(ValueError, match="process_noise must be a ProcessNoise, None or 'log'"):
        validate(rig, [log], replicas=1, process_noise="mine")
