"""`furuta-gym sysid` end to end: logs in, calibrated YAML and PNG report out."""

import numpy as np
import pytest

from furuta_gym import FurutaParams, as_params
from furuta_gym.cli import main
from furuta_gym.sysid import synth


@pytest.mark.slow
def test_sysid_cli_writes_yaml_and_report(tmp_path, capsys):
    rig = FurutaParams().replace(m2=0.07, B_theta=2e-4, Tf_alpha=3e-4)
    paths = [log.to_csv(tmp_path / f"{log.name}.csv") for log in synth.protocol_logs(rig, seed=7, scale=0.4)]
    out = tmp_path / "rig.yaml"
    rc = main(
        [
            "sysid",
            *map(str, paths),
            "--base",
            "seed-rig",
            "--out",
            str(out),
            "--segment",
            "1.0",
            "--max-segments",
            "3",
            "--max-nfev",
            "2",
        ]
    )
    assert rc == 0
    captured = capsys.readouterr()
    text = captured.out
    progress = [line for line in captured.err.splitlines() if line.startswith("sysid [")]  # a line per phase
    assert (
        "least squares + output-error refinement of" in progress[0] and "at the 8 Hz derivative cutoff" in progress[0]
    )
    assert [line.split("] ")[1][:26] for line in progress[1:3]] == [
        "sensitivity refit 1/2 at 4",
        "sensitivity refit 2/2 at 2",
    ]
    assert "s left)" in progress[1] and "scoring log 1/" in progress[3] and "s left)" in progress[4]
    assert "fit and scores done in" in progress[-1] and len(progress) == 3 + len(paths) + 1
    assert "95 % CI" in text and "NRMSE fit %" in text and "chirp" in text
    p = as_params(str(out))  # what gymnasium.make(..., params="rig.yaml") does
    for k in ("C1", "C2", "C3", "C4"):
        assert abs(getattr(p, k) / getattr(rig, k) - 1) < 0.02, k
    assert out.read_text().startswith("# furuta-gym sysid")
    png = out.with_suffix(".png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_sysid_cli_reports_bad_logs(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,voltage,theta,alpha\n0,0,0,3.1\n0.001,0,nan,3.1\n")
    assert main(["sysid", str(bad), "--out", str(tmp_path / "r.yaml")]) == 2
    err = capsys.readouterr().err
    assert "line 3: non-finite value 'nan' in column 'theta'" in err


@pytest.mark.slow
def test_sysid_cli_writes_excitations(tmp_path, capsys):
    assert main(["sysid", "--excitations", str(tmp_path)]) == 0
    files = sorted(f.name for f in tmp_path.iterdir())
    assert files == ["chirp_command.csv", "constant_command_command.csv", "pendulum_decay_command.csv"]
    from furuta_gym.deploy.record import load_excitation

    t, v, _, _ = load_excitation(tmp_path / "chirp_command.csv")
    assert np.max(np.abs(v)) <= FurutaParams().V_cmd_max and np.all(np.diff(t) > 0)


def check_randomization_out(rig_path, dr_path):
    """The randomization sysid wrote: centred on the written rig (factors around 1, the identified torque
    scale among them), its process noise the YAML's; an env made with both draws rigs around it."""
    import gymnasium as gym
    import yaml

    from furuta_gym.sim.randomization import as_randomization

    dr = as_randomization(str(dr_path))
    pn = yaml.safe_load(rig_path.read_text())["identification"]["process_noise"]
    assert dr.process_noise.rms == pn["rms"] > 0 and dr.process_noise.tau == pn["tau"] > 0
    assert {"K_T", "I1zz"} <= set(dr.params) and not {"m2", "inertia"} & set(dr.params), dr.params  # C3, C4 known
    assert all(d.low < 1 < d.high for d in dr.params.values()), dr.params
    env = gym.make("FurutaBalance-v0", params=str(rig_path), randomization=str(dr_path)).unwrapped
    rig = as_params(str(rig_path))
    drawn = []
    for seed in range(3):
        env.reset(seed=seed)
        env.step(np.zeros(1, np.float32))
        drawn.append(env.params.K_T / rig.K_T)
        assert env.data.qfrc_applied[0] != 0.0
    lo, hi = dr.params["K_T"].bounds
    assert len(set(drawn)) == 3 and all(lo <= f <= hi for f in drawn), drawn


def test_sysid_cli_closed_loop_with_known_parts(tmp_path, capsys):
    from furuta_gym.sysid import closedloop

    rig = as_params("qube-servo-2")
    path = closedloop.balance_log(rig, 5.0, seed=3).to_csv(tmp_path / "balance.csv")
    out = tmp_path / "qube.yaml"
    rc = main(
        [
            "sysid",
            str(path),
            "--base",
            "qube-servo-2",
            "--known",
            "m2=0.024",
            "l2=0.129",
            "l21=0.0645",
            "--no-sensitivity",
            "--max-windows",
            "30",
            "--out",
            str(out),
            "--randomization-out",
            str(tmp_path / "dr.yaml"),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert f"randomization={tmp_path / 'dr.yaml'}" in text and "process noise (arm torque" in text
    check_randomization_out(out, tmp_path / "dr.yaml")
    assert "identified by prediction error" in text and "closed-loop or balanced logs: balance" in text
    assert "torque scale K_T K_A / R = " in text and "identified from the known parts" in text
    assert "NOT MEANINGFUL" in text and "0.25 s ahead" in text and "V_cmd_max = 5 V" in text
    p = as_params(str(out))
    assert abs(p.C4 / rig.C4 - 1) < 0.03 and abs(p.K_T * p.K_A / p.R / (rig.K_T * rig.K_A / rig.R) - 1) < 0.05
    assert "# warning:" in out.read_text()


def test_randomization_out_carries_the_fitted_deadband_delay_and_spring(tmp_path, capsys):
    """`sysid --spring --deadband --delay --randomization-out` on a closed-loop log of a QUBE with a cable,
    a deadband and a 1 ms delay: the YAML loads, holds the rig's deadband and delay as factors over
    their 95 % intervals (the identification section's), and FurutaBalance-v0 with it draws the rig's
    deadband and delay inside those intervals, the same for the same seed."""
    import gymnasium as gym
    import yaml

    from furuta_gym.sim.randomization import as_randomization
    from furuta_gym.sysid import closedloop

    truth = as_params("qube-servo-2").replace(deadband=0.05, delay=1e-3, K_theta=6e-4, theta_rest=-0.15)
    path = closedloop.balance_log(truth, 6.0, seed=5).to_csv(tmp_path / "balance.csv")
    out, dr_path = tmp_path / "qube.yaml", tmp_path / "dr.yaml"
    argv = ["sysid", str(path), "--base", "qube-servo-2", "--no-sensitivity", "--max-windows", "40"]
    argv += ["--spring", "--deadband", "--delay", "--out", str(out), "--randomization-out", str(dr_path)]
    assert main(argv) == 0
    capsys.readouterr()
    dr = as_randomization(str(dr_path))
    amp = yaml.safe_load(out.read_text())["identification"]["amplifier"]
    rig = as_params(str(out))
    assert rig.deadband == amp["deadband"] > 0 and rig.delay == amp["delay"] > 0
    interval = {k: (amp[k] - 1.96 * amp[f"{k}_std"], amp[k] + 1.96 * amp[f"{k}_std"]) for k in ("deadband", "delay")}
    for k in ("deadband", "delay"):
        lo, hi = dr.params[k].bounds
        assert dr.params[k].relative and lo < 1 < hi
        assert lo * getattr(rig, k) == pytest.approx(max(interval[k][0], 0.05 * getattr(rig, k)))
        assert hi * getattr(rig, k) == pytest.approx(interval[k][1])
    rest = dr.params["theta_rest"]  # the spring is resolved on this log: its rest angle as absolute angles
    assert not rest.relative and rest.low < rig.theta_rest < rest.high and "K_theta" in dr.params
    env = gym.make("FurutaBalance-v0", params=str(out), randomization=str(dr_path)).unwrapped

    def drawn(seed):
        env.reset(seed=seed)
        return env.params.deadband, env.params.delay

    draws = [drawn(s) for s in range(4)]
    assert drawn(2) == draws[2] and len(set(draws)) == 4
    for db, dl in draws:
        assert interval["deadband"][0] <= db <= interval["deadband"][1]
        assert max(interval["delay"][0], 0.0) <= dl <= interval["delay"][1]
