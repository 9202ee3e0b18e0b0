"""`--skip auto`: the start-up transient of a closed-loop log, detected (furuta_gym.sysid.transient)."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from furuta_gym import as_params
from furuta_gym.sysid import closedloop, fit, synth
from furuta_gym.sysid.logs import load_log
from furuta_gym.sysid.transient import start_transient

QUBE = as_params("qube-servo-2")
REAL = Path(__file__).resolve().parent / "data" / "real" / "decar_qube"


@pytest.mark.parametrize("hold", [0.0, 0.3, 0.6])
def test_a_hand_hold_is_detected_to_within_a_few_samples(hold):
    """A synthetic balance run whose first `hold` s a hand holds the rig away from upright while the
    controller already pushes: detected within 30 ms after the release (the 0.1 s windows' lag); none without a hold."""
    for seed in (1, 2):
        log = closedloop.balance_log(QUBE, 8.0, seed=seed, hold=hold, x0=(0.1, 0.0, 0.05, 0.0))
        t = start_transient(log)
        assert hold <= t <= hold + 0.03 if hold else t == 0.0, (seed, t)


def test_the_real_hand_releases_are_found_and_a_settled_log_has_none():
    """The DECAR logs' start (the derivative kick at the rail, the arm barely moving, the loop settling):
    0.3 to 1 s (measured 0.46, 0.77, 0.59 s; reports/2026-12-22-sysid-real-logs.md); the same logs with
    their first second cut start settled."""
    found = {}
    for path in sorted(REAL.glob("balance_*.csv.gz")):
        log = load_log(path, counts_per_rev=2048)
        found[log.name] = start_transient(log)
        assert start_transient(fit.skip_start([log], 1.0)[0]) == 0.0
    assert len(found) == 3 and all(0.3 <= t <= 1.0 for t in found.values()), found


def test_skip_auto_leaves_open_loop_logs_whole_and_names_what_it_cannot_find():
    logs = synth.protocol_logs(as_params("seed-rig"), seed=1, scale=0.4)
    assert fit.start_skips(logs, "auto") == [0.0] * len(logs)
    assert [a is b for a, b in zip(fit.skip_start(logs, "auto"), logs)] == [True] * len(logs)
    log = closedloop.balance_log(QUBE, 4.0, seed=1, name="fading")
    fading = replace(log, voltage=np.linspace(9.0, 0.1, len(log)))  # never settles in its first half
    with pytest.raises(ValueError, match="fading: no start-up transient end found .* give --skip SECONDS"):
        start_transient(fading)
    with pytest.raises(ValueError, match="skip must be a number of seconds >= 0 or 'auto'"):
        fit.start_skips([log], "sometimes")
    with pytest.raises(ValueError, match="settle must be > 0"):
        start_transient(log, settle=0.0)


def test_validate_skip_auto_scores_each_log_from_its_own_transient_end(capsys):
    from furuta_gym.cli import main
    from furuta_gym.sysid.validate import validate

    log = load_log(REAL / "balance_610_277_801.csv.gz", counts_per_rev=2048)
    res = validate(QUBE, [log], skip="auto", stride=0.5)
    t = res["skips"][log.name]
    assert t == start_transient(log) and res["skip"] == "auto"
    whole = validate(QUBE, [log], stride=0.5)
    assert res["logs"][log.name]["starts"] < whole["logs"][log.name]["starts"]
    argv = ["sysid", "validate", "qube-servo-2", str(REAL / "balance_610_277_801.csv.gz"), "--counts-per-rev"]
    assert main(argv + ["2048", "--stride", "0.5", "--skip", "auto"]) == 0
    assert f"start-up transient left out (--skip auto): {log.name} {t:.3g} s" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(argv + ["2048", "--skip", "-1"])
    assert "must be a number of seconds >= 0 or 'auto', got '-1'" in capsys.readouterr().err
