"""``furuta-gym sysid``: logs of the rig -> calibrated FurutaParams YAML, printed fit, PNG report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from furuta_gym.rig.firmware import ARM_LIMIT_RAD
from furuta_gym.sim.params import as_params


def _arm_limit(text: str) -> float | None:
    if text.lower() == "none":
        return None
    value = float(text)
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be an angle > 0 rad or 'none', got {text!r}")
    return value


def _skip(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0 or 'auto', got {text!r}")
    return value


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sysid",
        help="identify a rig from logs (CSV t,voltage,theta,alpha) and write its FurutaParams YAML",
        description="Fit C1..C4 and joint friction to rig logs (open loop: least squares on the equations of "
        "motion, then output error on the MuJoCo model; closed loop or balanced: short-horizon "
        "prediction error); write a FurutaParams YAML and a PNG report. "
        "'furuta-gym sysid validate PARAMS LOG...' scores a calibrated rig (preset or YAML) on logs it was "
        "not fitted to: k-step-ahead prediction fit over every start, beside the noise ceiling (--json).",
    )
    p.add_argument("logs", nargs="*", type=Path, help="CSV logs: header t,voltage,theta,alpha (s, V, rad)")
    p.add_argument(
        "--base",
        default="seed-rig",
        help="preset or YAML of the rig's known parts: amplifier (K_T K_A "
        "sets the torque scale), rotor J, shape of the pendulum (default: seed-rig)",
    )
    p.add_argument("--out", type=Path, default=Path("rig.yaml"), help="calibrated FurutaParams YAML (default rig.yaml)")
    p.add_argument("--report", type=Path, default=None, help="PNG report path (default: OUT with .png)")
    p.add_argument("--counts-per-rev", type=int, default=None, help="angle columns are encoder counts, N per rev")
    p.add_argument(
        "--alpha-ref",
        choices=("upright", "hanging"),
        default="upright",
        help="where the file's alpha is zero (default upright, the package convention)",
    )
    p.add_argument("--no-refine", action="store_true", help="least squares only (skip the output-error refinement)")
    p.add_argument("--segment", type=float, default=2.0, help="output-error segment length [s] (default 2)")
    p.add_argument("--max-segments", type=int, default=24, help="output-error segments used, spread over the logs")
    p.add_argument("--max-nfev", type=int, default=15, help="output-error function evaluations (default 15)")
    p.add_argument("--cutoff", type=float, default=8.0, help="derivative low-pass corner [Hz] (default 8)")
    p.add_argument(
        "--method",
        choices=("auto", "ls-oe", "pem"),
        default="auto",
        help="estimator: ls-oe (least squares + output error, open-loop logs), pem (prediction error over "
        "short windows, consistent under feedback), auto (pem if a log is closed loop or balanced upright)",
    )
    p.add_argument(
        "--known",
        nargs="+",
        default=None,
        metavar="NAME=VALUE",
        help="measured parts that the fit keeps, e.g. m2=0.024 l2=0.129 l21=0.0645 (then the torque scale "
        "K_T K_A, or K_T K_A / R in voltage drive, is identified); K_T=.., K_A=.., R=.. fix the scale",
    )
    p.add_argument("--horizon", type=float, default=0.25, help="prediction-error window length [s] (default 0.25)")
    p.add_argument("--max-windows", type=int, default=400, help="prediction-error windows used, spread over the logs")
    p.add_argument(
        "--spring",
        action="store_true",
        help="also fit an arm spring (a cable): K_theta [N m/rad] and its torque at theta = 0, T_cable "
        "= K_theta theta_rest [N m] (prediction error only)",
    )
    p.add_argument(
        "--deadband",
        action="store_true",
        help="also fit the amplifier's deadband [V] (commands inside it give no torque; prediction error only)",
    )
    p.add_argument(
        "--delay",
        action="store_true",
        help="also fit the input delay [s] of the command, fractional (up to 20 ms; prediction error only)",
    )
    p.add_argument(
        "--per-log-bias",
        action="store_true",
        help="also fit a constant arm torque per log (each session's cable or arm encoder zero; prediction "
        "error only); validate: the k-step observer also fits one from each start's observation window",
    )
    p.add_argument(
        "--skip",
        type=_skip,
        default=0.0,
        metavar="SECONDS|auto",
        help="leave out the first SECONDS of every log, in the fit and its scores (start-up or "
        "hand-release transients; default 0); 'auto': each closed-loop log's start-up transient, "
        "detected (the command at the rail or pushing a still arm, until it settles)",
    )
    p.add_argument(
        "--no-sensitivity",
        action="store_true",
        help="skip the refits at cutoff/2 and 2.5 x cutoff that check the derivative filter's influence",
    )
    p.add_argument(
        "--excitations",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the calibration protocol's command files (t,voltage) for the base rig to DIR and exit",
    )
    p.add_argument(
        "--synthesize",
        type=Path,
        default=None,
        metavar="DIR",
        help="dry run: write synthetic logs of the protocol run on --rig to DIR and exit",
    )
    p.add_argument(
        "--randomization-out",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write a domain randomization YAML centred on the identified rig: its 95 %% intervals as "
        "factors and its process noise (train for it: --env-kwargs params=OUT randomization=FILE)",
    )
    p.add_argument("--json", type=Path, default=None, help="validate: write the scores to this JSON file")
    p.add_argument(
        "--stride", type=float, default=0.02, help="validate: spacing of the k-step starts [s] (default 0.02)"
    )
    p.add_argument(
        "--alpha-offset",
        type=float,
        default=0.0,
        help="validate: true minus logged pendulum angle [rad] (the fit's alpha_offset; default 0)",
    )
    p.add_argument(
        "--replica",
        type=int,
        default=0,
        metavar="N",
        help="validate: also score N closed-loop replicas of each log that names its controller (the rig "
        "plus the process noise of PARAMS' identification section, under the log's controller; default 0)",
    )
    p.add_argument(
        "--replica-noise",
        choices=("fitted", "log"),
        default="fitted",
        help="validate: the replicas' process noise: 'fitted', PARAMS' identification section (the fitted "
        "logs'); 'log', each log's own, estimated with PARAMS on it (a session's own arm torque)",
    )
    p.add_argument(
        "--plots",
        type=Path,
        default=None,
        metavar="DIR",
        help="validate: write predicted-vs-measured PNGs to DIR (made if missing): per log theta and alpha "
        "against time with the 0.1 / 0.25 / 0.5 s predictions, and beside its replica with --replica",
    )
    p.add_argument(
        "--arm-limit",
        type=_arm_limit,
        default=ARM_LIMIT_RAD,
        metavar="RAD|none",
        help="the firmware's arm soft limit [rad] that --excitations / --synthesize size the experiments for "
        "(the arm kept within 0.6 x it on the base rig; no operator step); 'none': an arm that "
        f"turns freely, full-size experiments and an arm-held free decay (default {ARM_LIMIT_RAD:.4g}, the "
        "reference firmware's)",
    )
    p.add_argument("--rig", default="seed-rig", help="rig simulated by --synthesize (preset or YAML)")
    p.add_argument("--seed", type=int, default=0, help="noise seed for --synthesize")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from furuta_gym.sysid import experiments, synth
    from furuta_gym.sysid.fit import identify
    from furuta_gym.sysid.logs import load_log
    from furuta_gym.sysid.report import plot, rig_yaml, table

    if args.logs and str(args.logs[0]) == "validate":
        return run_validate(args)
    base = as_params(args.base)
    if args.excitations or args.synthesize:
        rig = as_params(args.rig) if args.synthesize else base
        out = args.excitations or args.synthesize
        out.mkdir(parents=True, exist_ok=True)
        if args.arm_limit is not None:
            print(
                f"sizing the experiments on {args.rig if args.synthesize else args.base} (simulated) to keep the arm "
                f"well inside the {args.arm_limit:.3g} rad arm limit (--arm-limit) ...",
                flush=True,
            )
        for i, e in enumerate(experiments.protocol(rig, arm_limit=args.arm_limit)):
            if args.excitations:
                print(f"wrote {e.to_csv(out / f'{e.name}_command.csv')}  ({e.instructions})")
            else:
                log = synth.synth_log(
                    rig, e.voltage, e.dt, e.x0, e.arm_held, seed=args.seed + i, name=e.name, experiment=e.name
                )
                print(f"wrote {log.to_csv(out / f'{e.name}.csv')}")
        return 0
    if not args.logs:
        raise SystemExit("furuta-gym sysid: give at least one log (or --excitations / --synthesize DIR)")
    logs = [load_log(path, args.counts_per_rev, args.alpha_ref) for path in args.logs]
    nyq = 0.5 / min(log.dt for log in logs)
    sens = None if args.no_sensitivity else [c for c in (args.cutoff / 2, args.cutoff * 2.5) if c < 0.8 * nyq]
    result = identify(
        logs,
        base,
        refine=not args.no_refine,
        segment=args.segment,
        max_segments=args.max_segments,
        max_nfev=args.max_nfev,
        cutoff=args.cutoff,
        method=args.method,
        known=args.known,
        horizon=args.horizon,
        sensitivity=sens,
        max_windows=args.max_windows,
        spring=args.spring,
        skip=args.skip,
        progress=lambda line: print(f"sysid {line}", file=sys.stderr, flush=True),
        deadband=args.deadband,
        delay=args.delay,
        per_log_bias=args.per_log_bias,
    )
    print(table(result))
    args.out.write_text(rig_yaml(result))
    report = args.report or args.out.with_suffix(".png")
    plot(result, report)
    print(f"wrote {args.out} (use: gymnasium.make(..., params={str(args.out)!r})) and {report}")
    if args.randomization_out:
        from furuta_gym.sysid.randomize import rig_randomization

        rig_randomization(result, name=args.out.stem).to_yaml(args.randomization_out)
        print(
            f"wrote {args.randomization_out} (train for this rig: --env-kwargs params={args.out} "
            f"randomization={args.randomization_out})"
        )
    return 0


def run_validate(args: argparse.Namespace) -> int:
    """``furuta-gym sysid validate PARAMS LOG...``."""
    from furuta_gym.sysid.logs import load_log
    from furuta_gym.sysid.validate import plot_dir, plot_validation, table, validate, write_json

    if len(args.logs) < 3:
        raise SystemExit("furuta-gym sysid validate: give PARAMS (preset or YAML) and at least one log")
    params = as_params(str(args.logs[1]))
    logs = [load_log(path, args.counts_per_rev, args.alpha_ref) for path in args.logs[2:]]
    if args.replica < 0:
        raise SystemExit(f"furuta-gym sysid validate: --replica must be >= 0, got {args.replica}")
    if args.plots is not None:
        plot_dir(args.plots)  # a bad DIR fails before the scoring
    noise = process_noise_of(args.logs[1]) if args.replica else None
    if args.replica and args.replica_noise == "log":
        print("closed-loop replicas with each log's own process noise (estimated with PARAMS on it)")
    elif args.replica:
        print(f"closed-loop replicas with process noise {noise or 'none (PARAMS records none)'}")
    result = validate(
        params,
        logs,
        stride=args.stride,
        alpha_offset=args.alpha_offset,
        skip=args.skip,
        replicas=args.replica,
        process_noise="log" if args.replica_noise == "log" else noise,
        cpr=args.counts_per_rev,
        bias=args.per_log_bias,
    )
    print(table(result))
    if args.json:
        print(f"wrote {write_json(result, args.json)}")
    if args.plots is not None:
        paths = plot_validation(
            params,
            logs,
            args.plots,
            stride=args.stride,
            alpha_offset=args.alpha_offset,
            skip=args.skip,
            replica_plot=bool(args.replica),
            process_noise="log" if args.replica_noise == "log" else noise,
            cpr=args.counts_per_rev,
        )
        print("wrote " + ", ".join(map(str, paths)))
    return 0


def process_noise_of(source: Path):
    """The process noise in a calibrated rig YAML's `identification` section, None without one."""
    from furuta_gym.sim.randomization import ProcessNoise
    from furuta_gym.sim.yamlio import load_yaml

    if not source.is_file():
        return None
    pn = ((load_yaml(source, "FurutaParams") or {}).get("identification") or {}).get("process_noise")
    return None if not pn else ProcessNoise(float(pn["rms"]), float(pn["tau"]))
