"""`harvester field plan` and `harvester trial`: lay out a trial's floor, run it virtually, report it."""

from __future__ import annotations

import math
from pathlib import Path

from harvester_common.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("field", help="the floor of a field trial: plan where the tags go")
    fsub = p.add_subparsers(dest="field_command", metavar="COMMAND", required=True)
    q = fsub.add_parser("plan", help="place the tags of a distribution on the simulator's arena: plan.csv, a "
                                     "printable map (plan.pdf) and the tag sheet (tags.pdf)",
                        description="Places the tags by the simulator's own generator on the simulator's own arena "
                                    "(the distribution's grid of 8 cm cells, the beacon on the nest's cell), the "
                                    "same cells as the simulator's layout of the same seed, except that nothing lies "
                                    "within --clear-cm of the beacon (its cylinder and the ring the robots start "
                                    "on): a pile there is slid straight out until clear. Tags beyond the robots' "
                                    "5 m fence are laid too, as the simulator has them; --radius-cm lays them only "
                                    "within that of the beacon instead.")
    q.add_argument("--distribution", default="clustered",
                   help="clustered, powerlaw, random, or a distribution file (TOML/JSON) (default clustered)")
    q.add_argument("--seed", type=int, default=1, help="layout seed (default 1)")
    q.add_argument("-o", "--out", type=Path, required=True, help="folder for plan.csv, plan.pdf and tags.pdf")
    q.add_argument("--radius-cm", type=float, default=None, metavar="CM",
                   help="lay the tags only within this of the beacon, placing them afresh there (470: the 5 m fence "
                        "less the robots' margin, this command's floor before it took the simulator's arena); "
                        "default: the simulator's whole arena")
    q.add_argument("--clear-cm", type=float, default=None, metavar="CM",
                   help="nothing within this of the beacon: its cylinder and the ring the robots are set down on, "
                        "50 cm out, under their 12 cm chassis (default 62)")
    q.set_defaults(func=cmd_field_plan)

    p = sub.add_parser("trial", help="a field trial: N robots against one nest (--virtual: without hardware), "
                                     "or the report of a real one (trial report)",
                       description="harvester trial --virtual runs N robot apps, each with its own stand-in "
                                   "firmware on its own serial port, on one floor of tags against one real nest "
                                   "server, all on one simulated clock; it writes trial.json, the nest's export "
                                   "and report.md to --out. harvester trial report writes the same report for a "
                                   "real run from the nest's database.")
    p.add_argument("--virtual", action="store_true", help="run a virtual trial (required: a real trial is run "
                                                         "with the nest server and each robot's app)")
    p.add_argument("--robots", type=int, default=6, help="robots in the swarm (default 6)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--plan", type=Path, help="plan.csv from harvester field plan")
    where.add_argument("--distribution", help="clustered, powerlaw, random or a file: a plan is made with --seed")
    p.add_argument("--seed", type=int, default=1, help="the trial's seed (the layout, every robot's draws) (default 1)")
    p.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (default 60, as the paper's trials)")
    p.add_argument("--speed", default="max", help="simulated seconds per wall second, or max (default max); "
                                                  "the result is the same at any speed")
    p.add_argument("--out", type=Path, help="the trial's folder (default runs/trial-SEED)")
    p.add_argument("--strategy", type=Path, help="strategy.json the robots' firmware carries and the run runs "
                                                 "(default firmware/default_strategy.json)")
    p.add_argument("--firmware", choices=("standin", "emulated"), default="standin",
                   help="standin: the Python stand-in of the firmware (default); emulated: the real Uno image "
                        "in simavr, one harness per robot (slower)")
    p.add_argument("--fault", action="append", default=[], metavar="KIND@S+D[:ROBOT]",
                   help="kill-app, kill-nest, unplug or hide-beacon at S simulated seconds for D seconds, "
                        "e.g. kill-app@120+30:2 (repeatable)")
    p.add_argument("--port", type=int, default=0, help="the nest server's loopback port (default: a free one)")
    p.add_argument("--prediction-runs", type=int, default=100, help="simulated hours behind the prediction (default 100)")
    p.add_argument("--robot-profile", metavar="NAME|FILE.toml",
                   help="the virtual robots' physical error: a named profile (ideal, iant-2015, …) or a profile "
                        "file (README: the virtual iAnt; default iant-2015 with the stand-in firmware, ideal with "
                        "the emulated one)")
    p.add_argument("--calibration", action="store_true",
                   help="calibration rounds instead of foraging: travel to a tag of the plan, a pass over it, the "
                        "survey, the fix; writes calibration/ (the operator's sheet and the observation CSVs)")
    p.add_argument("--calibration-rounds", type=int, default=20, metavar="N",
                   help="with --calibration: rounds per robot with a clear leg (default 20, the paper's 20 trials "
                        "× 6 robots = 120 per kind); the trial ends when every robot has done them, or at --minutes")
    p.add_argument("--hold-seconds", type=float, default=0.0,
                   help="with --calibration: how long a robot holds still at each stop (default 0 in a virtual "
                        "trial, whose operator measures at once)")
    p.add_argument("--decode-every-frame", action="store_true",
                   help="decode every down-camera frame, those with no tag in view too (default: a seeded 3%% of "
                        "those; the trial is the same, slower: the check that the skip changes nothing)")
    p.add_argument("--durability", choices=("power-loss", "crash"), default="power-loss",
                   help="what the virtual robots' outboxes and the nest's database survive: power-loss (default: "
                        "every commit fsynced, as on a real robot and nest) or crash (a commit survives a killed app "
                        "or nest, the trial's faults, not the machine's power loss; faster on disk; the same trial)")
    p.set_defaults(func=cmd_trial)
    tsub = p.add_subparsers(dest="trial_command", metavar="report")
    r = tsub.add_parser("report", help="the report of a run from the nest's database (a real trial)")
    r.add_argument("--run", required=True, help="the run's name")
    r.add_argument("--db", type=Path, required=True, help="the nest's database file")
    r.add_argument("--plan", type=Path, required=True, help="the plan.csv the tags were laid from")
    r.add_argument("-o", "--out", type=Path, required=True, help="the report's folder")
    r.add_argument("--strategy", type=Path, help="strategy.json for the simulator's prediction "
                                                 "(default: the run's own parameters)")
    r.add_argument("--distribution", help="the plan's distribution, for the prediction on fresh layouts "
                                          "(default: the run's; otherwise the plan's own layout)")
    r.add_argument("--prediction-runs", type=int, default=100)
    r.set_defaults(func=cmd_trial_report)


MAX_PLAN_SIDE = 512  # cells (8 cm) a side of a plan's distribution: the fence spans 125, the standard arena


def _make_plan(distribution: str, seed: int, **kwargs):
    """make_plan, for a distribution whose grid a field can hold: placing piles works on the whole
    grid, and a 20000 × 20000 one took 3 GB and minutes for a floor of 125 × 125 cells."""
    from sim.worlds import get_distribution

    from .plan import make_plan

    dist = get_distribution(distribution)
    if max(dist.width, dist.height) > MAX_PLAN_SIDE:
        raise UserError(f"{dist.name}: a grid of {dist.width} × {dist.height} cells is larger than a field plan "
                        f"takes ({MAX_PLAN_SIDE} a side; the 5 m fence spans 125 cells of 8 cm)")
    return make_plan(distribution, seed, **kwargs)


def _plan_for(args):
    from .plan import FENCED_CLEAR_CM, PLAN_RADIUS_CM, load_plan

    if args.plan is not None:
        plan = load_plan(args.plan)
        return plan
    if getattr(args, "calibration", False):
        # the calibration rounds' floor (their targets lie within the fence in any case), on which
        # its benchmark and known answers were drawn (plan.fenced_plan)
        return _make_plan(args.distribution or "clustered", args.seed, radius_cm=PLAN_RADIUS_CM,
                          clear_cm=FENCED_CLEAR_CM)
    return _make_plan(args.distribution or "clustered", args.seed)


def cmd_field_plan(args) -> int:
    from .plan import CLEAR_CM, FENCE_CM, write_plan

    if args.radius_cm is not None and not math.isfinite(args.radius_cm):
        raise UserError("--radius-cm must be a number")
    clear_cm = CLEAR_CM if args.clear_cm is None else args.clear_cm
    if not math.isfinite(clear_cm) or clear_cm <= 0:
        raise UserError("--clear-cm must be a positive number")
    plan = _make_plan(args.distribution, args.seed, radius_cm=args.radius_cm, clear_cm=clear_cm)
    files = write_plan(plan, args.out)
    moved = "" if plan.moved is None else \
        f" ({plan.moved} slid out of it from where the simulator's layout of this seed has them)"
    print(f"{len(plan)} tags of {plan.distribution} (seed {args.seed}) {plan.floor_words()}{moved}; "
          f"{plan.beyond()} beyond the robots' {FENCE_CM:g} cm fence:")
    for f in files:
        print(f"  {f}")
    return 0


def _speed(text: str) -> float | None:
    if str(text).lower() == "max":
        return None
    try:
        v = float(text)
    except ValueError:
        raise UserError(f"--speed {text!r}: a positive number, or max") from None
    if not (math.isfinite(v) and v > 0):
        raise UserError(f"--speed {text!r}: a positive number, or max")
    return v


def cmd_trial(args) -> int:
    from .trial import Fault, Trial, TrialOptions

    if getattr(args, "trial_command", None):
        return args.func(args)
    from harvester_common.bounds import check_port_free

    check_port_free(args.port)
    if not args.virtual:
        raise UserError("give --virtual for a virtual trial; a real trial runs with `harvester nest serve` and each "
                        "robot's `harvester robot` (README: a real trial step by step), then `harvester trial report`")
    if not 1 <= args.prediction_runs <= 10_000:
        raise UserError("--prediction-runs must be 1…10000")
    if args.robots < 1:
        raise UserError(f"--robots must be at least 1, got {args.robots}")
    from .profile import load_profile

    if (args.calibration or args.hold_seconds) and not args.virtual:
        raise UserError("--calibration here needs --virtual; on real robots: harvester robot --calibration-plan")
    if args.hold_seconds and not args.calibration:
        raise UserError("--hold-seconds goes with --calibration")
    profile = load_profile(args.robot_profile) if args.robot_profile is not None else None
    plan = _plan_for(args)
    out = args.out or Path("runs") / f"trial-{args.seed}"
    options = TrialOptions(robots=args.robots, plan=plan, seed=args.seed, minutes=args.minutes, out=out,
                           speed=_speed(args.speed), strategy_path=args.strategy,
                           faults=[Fault.parse(f, args.robots) for f in args.fault], port=args.port,
                           prediction_runs=args.prediction_runs, firmware=args.firmware, profile=profile,
                           calibration=args.calibration, hold_s=args.hold_seconds,
                           calibration_rounds=args.calibration_rounds, decode_every_frame=args.decode_every_frame,
                           durability=args.durability,
                           on_start=lambda t: print(f"nest server at {t.url}, run {t.run_name!r}; the dashboard:\n"
                                                    f"  {t.dashboard}", flush=True))
    trial = Trial(options)
    rec = trial.run()
    pred = rec["sim_prediction"]
    print(f"{rec['collected']} tags collected by {rec['robots']} robots in {rec['minutes']:g} min "
          f"(per robot: {', '.join(f'{k} {v}' for k, v in rec['collected_per_robot'].items())}); "
          f"the simulator predicts {pred['mean']:.1f} ± {pred['sd']:.1f}: ratio {rec['ratio']}")
    print(f"{trial.wall_seconds:.1f} s of wall time; report: {out / 'report.md'}")
    if rec["errors"]:
        print("robot apps that ended with an error: " + "; ".join(rec["errors"]))
    if rec.get("lost"):
        print("incomplete: records that never reached the nest: "
              + ", ".join(f"{kind} {n}" for kind, n in rec["lost"].items()) + f" (trial.json: lost)")
    if "calibration" in rec:
        cal = rec["calibration"]
        print(f"calibration: {cal['rounds']} rounds; observations: "
              + ", ".join(f"{k} {n}" for k, n in cal["observations"].items())
              + f"; next: harvester errormodel fit {out} -o robot.toml")
    return 1 if rec.get("lost") else 0


def cmd_trial_report(args) -> int:
    from harvester_common.params import as_vector
    from sim.strategy import load_strategy

    from .plan import load_plan
    from .report import predict, read_run, write_report

    if not 1 <= args.prediction_runs <= 10_000:
        raise UserError("--prediction-runs must be 1…10000")
    plan = load_plan(args.plan)
    records = read_run(args.db, args.run)
    run = records["run"]
    if args.strategy:
        vector = load_strategy(args.strategy).vector
    elif run.get("parameters"):
        vector = as_vector(run["parameters"])
    else:
        raise UserError(f"run {args.run!r} carries no strategy: give --strategy for the simulator's prediction")
    if not records["stopped"]:
        raise UserError(f"run {args.run!r} has not been stopped, so it has no length yet: stop it first "
                        f"(harvester nest stop-run --db {args.db} {args.run})")
    distribution = args.distribution or run["distribution"]
    plan.distribution = distribution
    sim_distribution = distribution
    if args.distribution is not None:
        from sim.worlds import get_distribution

        sim_distribution = get_distribution(args.distribution)  # a broken file is refused, not ignored
    minutes = round(records["ticks"] * 0.5 / 60.0, 3)
    robots = max(1, len(records["robots"]))
    prediction = predict(vector, sim_distribution, plan, robots, minutes, int(run["seed"]), args.prediction_runs) \
        if minutes > 0 else None
    on_plan = predict(vector, sim_distribution, plan, robots, minutes, int(run["seed"]), args.prediction_runs,
                      on_plan=True) if minutes > 0 else None
    rec = write_report(args.out, records, plan, prediction,
                       {"robots": robots, "minutes": minutes, "distribution": distribution, "seed": run["seed"],
                        "firmware": "real"}, on_plan=on_plan)
    print(f"{rec['collected']} tags collected by {robots} robots in {minutes:g} min; report: {args.out / 'report.md'}")
    return 0
