"""`harvester field plan` and `harvester trial`: lay out a trial's floor, run it virtually, report it."""

from __future__ import annotations

import argparse
import sys
import math
from pathlib import Path

from harvester_common.bounds import check_port_free
from harvester_common.errors import UserError
from harvester_common.params import as_vector
from harvester_common.units import TICK_S
from host.nest.export import run_clock
from host.nest.records import read_run
from host.nest.scene import export_mcap
from host.nest.scene import summary as mcap_summary
from host.plan.choice import checked_plan, plan_for
from host.plan.folder import write_plan
from host.plan.layout import CLEAR_CM, FENCE_CM, plan_tags
from host.plan.origin import resolve_plan
from sim.strategy import load_strategy

from .batch import TrialSpec, check_specs, parse_seeds, repeat_seeds, run_batch, summary
from .profile import load_profile
from .record import read_trial, read_truth
from .report import interval_words, predict, prediction_model, two_digits, write_report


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
    q.add_argument("--paper", choices=("a4", "letter", "a3"), default="a4",
                   help="the paper plan.pdf is printed on, at 100 %% (actual size): each page states its scale "
                        "(default a4)")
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
    p.add_argument("--plan", type=Path, help="plan.csv from harvester field plan (its plan.json beside it says "
                                              "what it was made from)")
    p.add_argument("--distribution", help="clustered, powerlaw, random or a file: without --plan a plan is made "
                                          "with --seed; with --plan, the plan's distribution (checked against its "
                                          "plan.json), for the prediction on fresh layouts")
    p.add_argument("--seed", type=int, default=None,
                   help="the trial's seed: every robot's draws, and the layout when the trial makes its plan; with "
                        "--plan the plan fixes the layout (default 1); with --repeat the first seed")
    p.add_argument("--run", metavar="NAME", help="the run's name in the nest and the report (default: --out's "
                                                 "folder name)")
    many = p.add_mutually_exclusive_group()
    many.add_argument("--seeds", metavar="A:B[,C…]",
                      help="a batch: one trial per seed, A:B (both included), single seeds or a comma-separated mix "
                           "(1:10, 1:5,9), each in its own folder OUT/seed-S, all in the table OUT/trials.csv; run "
                           "again with the same options, it skips the trials that finished")
    many.add_argument("--repeat", type=int, metavar="N",
                      help="a batch of N trials on the seeds --seed … --seed + N − 1 (as --seeds)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None,
                    help="with --seeds or --repeat: trials at once on this machine, each in its own process "
                         "(default: all cores)")
    ex.add_argument("--dask-scheduler", metavar="ADDR",
                    help="with --seeds or --repeat: run the trials on a running Dask cluster, tcp://HOST:PORT "
                         "(--out a folder every worker sees at the same path)")
    ex.add_argument("--dask-local", type=int, metavar="K",
                    help="with --seeds or --repeat: start a local Dask cluster of K workers for the trials")
    p.add_argument("--minutes", type=float, default=60.0, help="simulated minutes (default 60, as the paper's trials)")
    p.add_argument("--speed", default="max", help="simulated seconds per wall second, or max (default max); "
                                                  "the result is the same at any speed")
    p.add_argument("--out", type=Path, help="the trial's folder (default runs/trial-SEED); a batch's folder "
                                             "(required with --seeds or --repeat)")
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
    p.add_argument("--prediction-model", default="auto", metavar="auto|paper|PROFILE",
                   help="the prediction's model: paper (the iant error, none of the field's effects), a profile's "
                        "field reading (every field effect and the error model fitted from its calibration: "
                        "iant-2015), or auto (default): the robots' profile's reading where it was measured, "
                        "else paper")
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
    p.add_argument("--foxglove", type=int, metavar="PORT",
                   help="stream the trial live on a Foxglove WebSocket at this port, the same topics as trial export "
                        "(open it in Foxglove: Open connection, Foxglove WebSocket, ws://127.0.0.1:PORT)")
    p.add_argument("--foxglove-host", default="127.0.0.1", metavar="ADDRESS",
                   help="with --foxglove: the address to listen on (default 127.0.0.1, loopback only; 0.0.0.0 "
                        "shows the trial to the whole network)")
    p.add_argument("--decode-every-frame", action="store_true",
                   help="decode every down-camera frame, those with no tag in view too (default: a seeded 3%% of "
                        "those; the trial is the same, slower: the check that the skip changes nothing)")
    p.add_argument("--durability", choices=("power-loss", "crash"), default=None,
                   help="what the virtual robots' outboxes and the nest's database survive: power-loss (every "
                        "commit fsynced, as on a real robot and nest; the default for one trial) or crash (a commit "
                        "survives a killed app or nest, the trial's faults, not the machine's power loss; the "
                        "default for a batch, which runs an unfinished trial again and fsyncs a finished one whole; "
                        "faster on disk; the same trial)")
    p.add_argument("--robots-pass-through", action="store_true",
                   help="an ablation: the robots' rangers see the beacon but not one another, so robots never meet "
                        "(the field without its congestion); the prediction leaves congestion out too")
    p.add_argument("--robots-over-tcp", action="store_true",
                   help="the robots' apps reach the nest over its loopback TCP port (HTTP through uvicorn) "
                        "instead of calling its app in this process: the same trial, slower")
    p.set_defaults(func=cmd_trial)
    # Hidden from the usage line, where `report ...` looked required: the usage shows every form.
    tsub = p.add_subparsers(dest="trial_command", metavar="report|export", help=argparse.SUPPRESS)
    r = tsub.add_parser("report", help="the report of a run from the nest's database (a real trial)")
    r.add_argument("--run", required=True, help="the run's name")
    r.add_argument("--db", type=Path, required=True, help="the nest's database file")
    r.add_argument("--plan", type=Path, required=True, help="the plan.csv the tags were laid from (with its "
                                                             "plan.json, if it has one)")
    r.add_argument("-o", "--out", type=Path, required=True, help="the report's folder")
    r.add_argument("--strategy", type=Path, help="strategy.json for the simulator's prediction "
                                                 "(default: the run's own parameters)")
    r.add_argument("--distribution", help="the plan's distribution, for the prediction on fresh layouts "
                                          "(default: its plan.json's, checked against this; else the run's; "
                                          "otherwise the plan's own layout)")
    r.add_argument("--prediction-runs", type=int, default=100)
    r.add_argument("--prediction-model", default="paper", metavar="paper|PROFILE",
                   help="the prediction's model: paper (default: the iant error, none of the field's effects) or a "
                        "profile's field reading (iant-2015)")
    r.set_defaults(func=cmd_trial_report)
    e = tsub.add_parser("export", help="a virtual trial's folder as one MCAP file, for Foxglove (README: the trial "
                                       "in Foxglove)",
                        description="Writes the trial's record (the nest's nest.db, with the folder's plan.csv, "
                                    "truth.csv and trial.json) as one MCAP file of Foxglove's well-known schemas: each "
                                    "robot's estimated and true pose, the tags read and unread, the pheromone "
                                    "waypoints, the beacon and the fence, claims, events and faults as log messages. "
                                    "Times are the run clock (simulated seconds) from the run's start. A real run: "
                                    "harvester nest export RUN --format mcap.")
    e.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the trial's folder (trial --virtual --out)")
    e.add_argument("--format", choices=("mcap",), default="mcap", help="the file's format (default mcap)")
    e.add_argument("-o", "--output", type=Path, help="the file to write (default RUN_DIR/trial.mcap)")
    e.add_argument("--plan", type=Path, help="plan.csv for the tags (default RUN_DIR/plan.csv, when there)")
    e.add_argument("--run", help="the nest's run (default: trial.json's, else the database's only run)")
    e.set_defaults(func=cmd_trial_export)
    p.usage = "\n       ".join(_usage(q) for q in (p, r, e))
    p.epilog = ("harvester trial report --help: the options of the report of a real run; harvester trial export "
                "--help: the trial as one MCAP file.")


def _usage(parser) -> str:
    """parser's own usage line, without its 'usage: '."""
    return parser.format_usage().removeprefix("usage: ").strip()


def _plan_for(args):
    return plan_for(args.plan, args.distribution, args.seed, getattr(args, "calibration", False))


def cmd_field_plan(args) -> int:
    if args.radius_cm is not None and not math.isfinite(args.radius_cm):
        raise UserError("--radius-cm must be a number")
    clear_cm = CLEAR_CM if args.clear_cm is None else args.clear_cm
    if not math.isfinite(clear_cm) or clear_cm <= 0:
        raise UserError("--clear-cm must be a positive number")
    plan = checked_plan(args.distribution, args.seed, radius_cm=args.radius_cm, clear_cm=clear_cm)
    files = write_plan(plan, args.out, paper=args.paper)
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
    # heavy: the trial runs the simulator (numba), httpx and the serial link
    from .trial import Fault, Trial, TrialOptions

    if getattr(args, "trial_command", None):
        return args.func(args)
    if args.seeds is not None or args.repeat is not None:
        return cmd_trial_batch(args)
    if args.workers is not None or args.dask_scheduler is not None or args.dask_local is not None:
        raise UserError("--workers, --dask-scheduler and --dask-local go with a batch (--seeds or --repeat)")
    if args.seed is None:
        args.seed = 1
    check_port_free(args.port)
    if args.foxglove is not None:
        check_port_free(args.foxglove, args.foxglove_host, "--foxglove", "--foxglove-host")
    elif args.foxglove_host != "127.0.0.1":
        raise UserError("--foxglove-host goes with --foxglove PORT")
    if not args.virtual:
        raise UserError("give --virtual for a virtual trial; a real trial runs with `harvester nest serve` and each "
                        "robot's `harvester robot` (README: a real trial step by step), then `harvester trial report`")
    if not 1 <= args.prediction_runs <= 10_000:
        raise UserError("--prediction-runs must be 1…10000")
    if args.robots < 1:
        raise UserError(f"--robots must be at least 1, got {args.robots}")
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
                           prediction_runs=args.prediction_runs, prediction_model=args.prediction_model,
                           firmware=args.firmware, profile=profile,
                           calibration=args.calibration, hold_s=args.hold_seconds,
                           calibration_rounds=args.calibration_rounds, run_name=args.run, foxglove=args.foxglove,
                           foxglove_host=args.foxglove_host, decode_every_frame=args.decode_every_frame,
                           durability=args.durability or TrialOptions.durability, robots_pass_through=args.robots_pass_through,
                           robots_over_tcp=args.robots_over_tcp, on_start=_started)
    trial = Trial(options)
    rec = trial.run()
    pred = rec["sim_prediction"]
    if pred is not None:
        print(f"{rec['collected']} tags collected by {rec['robots']} robots in {rec['minutes']:g} simulated min "
              f"(per robot: {', '.join(f'{k} {v}' for k, v in rec['collected_per_robot'].items())}); "
              f"the simulator predicts {pred['mean']:.1f} ± {pred['sd']:.1f} ({pred['model']}): ratio "
              f"{two_digits(rec['ratio'])} (95 % interval {interval_words(rec['ratio_interval_95'])})")
    print(f"{rec['minutes']:g} simulated minutes in {trial.wall_seconds:.1f} s of wall time; run {rec['run']!r}; "
          f"report: {out / 'report.md'}")
    if rec["errors"]:
        print("robot apps that ended with an error: " + "; ".join(rec["errors"]))
    if rec.get("lost"):
        print("incomplete: records that never reached the nest: "
              + ", ".join(f"{kind} {n}" for kind, n in rec["lost"].items()) + " (trial.json: lost)")
    if "calibration" in rec:
        cal = rec["calibration"]
        fitted = (f"the fit: {out / 'robot.toml'} and robot.png" if cal["fit"].get("model")
                  else f"no fit: {cal['fit']['error']}")
        print(f"calibration: {cal['rounds']} rounds; observations: "
              + ", ".join(f"{k} {n}" for k, n in cal["observations"].items()) + f"; {fitted}")
    return 1 if rec.get("lost") else 0


def batch_specs(args) -> list:
    """The trials of `trial --virtual --seeds …` (or --repeat), one TrialSpec per seed."""
    if not args.virtual:
        raise UserError("give --virtual: a batch runs virtual trials")
    if args.seeds is not None and args.seed is not None:
        raise UserError("--seeds names every seed: leave out --seed (or give --seed S --repeat N)")
    if args.port:
        raise UserError("--port: each trial of a batch takes a free port of its own; leave --port out")
    if args.foxglove is not None or args.foxglove_host != "127.0.0.1":
        raise UserError("--foxglove: a batch streams none of its trials live; watch one with "
                        "harvester trial --virtual --seed S --foxglove PORT")
    if args.out is None:
        raise UserError("a batch needs --out: the folder its trials and its table go to")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else repeat_seeds(
        1 if args.seed is None else args.seed, args.repeat)
    if args.hold_seconds and not args.calibration:
        raise UserError("--hold-seconds goes with --calibration")
    speed = _speed(args.speed)
    return [TrialSpec(seed=s, robots=args.robots, minutes=args.minutes, distribution=args.distribution,
                      plan=None if args.plan is None else str(args.plan),
                      strategy=None if args.strategy is None else str(args.strategy),
                      robot_profile=args.robot_profile, firmware=args.firmware, speed=speed,
                      prediction_runs=args.prediction_runs, faults=tuple(args.fault), calibration=args.calibration,
                      calibration_rounds=args.calibration_rounds, hold_seconds=args.hold_seconds,
                      robots_pass_through=args.robots_pass_through, durability=args.durability or TrialSpec.durability,
                      robots_over_tcp=args.robots_over_tcp) for s in seeds]


def cmd_trial_batch(args) -> int:
    # heavy: the executors load the simulator (numba); tqdm for the bar
    from sim.executors import open_executor
    from sim.progress import bar

    specs = batch_specs(args)
    check_specs(specs)  # every problem in one line before a folder or a cluster is made
    with open_executor(args.workers, args.dask_scheduler, args.dask_local) as executor, \
            bar(len(specs), "trials", unit="trial") as progress:
        rows = run_batch(specs, args.out, executor, progress=progress.update, uniform=True)
    extra = " (trials.parquet beside it)" if (args.out / "trials.parquet").exists() else ""
    print(summary(rows))
    print(f"table: {args.out / 'trials.csv'}{extra}")
    return 0 if all(r["status"] == "ok" for r in rows) else 1


def _started(t) -> None:
    print(f"nest server at {t.url}, run {t.run_name!r}; the dashboard:\n  {t.dashboard}", flush=True)
    if t.live is not None:
        print(f"Foxglove: {t.live.url} (Foxglove: Open connection, Foxglove WebSocket)", flush=True)


def cmd_trial_report(args) -> int:
    from sim.worlds import BUILTIN  # heavy: numba, sim.worlds compiles its generator

    if not 1 <= args.prediction_runs <= 10_000:
        raise UserError("--prediction-runs must be 1…10000")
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
    # the plan's distribution: its plan.json's (--distribution checked against it), else
    # --distribution, else the run's when it is a built-in one, else a custom plan
    plan, sim_distribution, notes = resolve_plan(args.plan, args.distribution)
    if sim_distribution is None and run["distribution"] in BUILTIN:
        plan, sim_distribution, notes = resolve_plan(args.plan, run["distribution"])
        notes = [n.replace("(--distribution)", "(the run's)") for n in notes]
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    distribution = plan.distribution
    minutes = round(records["ticks"] * TICK_S / 60.0, 3)
    robots = max(1, len(records["robots"]))
    if args.prediction_model == "auto":
        raise UserError("--prediction-model auto needs the robots' profile, which a real run does not know: "
                        "give paper or a profile")
    prediction_model(args.prediction_model)  # an unknown model is refused before anything runs
    prediction = predict(vector, sim_distribution, plan, robots, minutes, int(run["seed"]), args.prediction_runs,
                         model=args.prediction_model) if minutes > 0 else None
    on_plan = predict(vector, sim_distribution, plan, robots, minutes, int(run["seed"]), args.prediction_runs,
                      on_plan=True, model=args.prediction_model) if minutes > 0 else None
    rec = write_report(args.out, records, plan, prediction,
                       {"robots": robots, "minutes": minutes, "distribution": distribution, "seed": run["seed"],
                        "firmware": "real", "clock": {**run_clock(run.get("notes")), "started_at": run["started_at"],
                                                      "stopped_at": run["stopped_at"]}}, on_plan=on_plan)
    print(f"{rec['collected']} tags collected by {robots} robots in {minutes:g} min; report: {args.out / 'report.md'}")
    return 0


def cmd_trial_export(args) -> int:
    folder = args.run_dir
    if not folder.is_dir():
        raise UserError(f"{folder}: no such trial folder")
    db = folder / "nest.db"
    if not db.is_file():
        raise UserError(f"{folder}: holds no nest.db, so it is not a virtual trial's folder (a real run: "
                        "harvester nest export RUN --format mcap)")
    trial = read_trial(folder / "trial.json") if (folder / "trial.json").exists() else None
    plan = args.plan or (folder / "plan.csv" if (folder / "plan.csv").exists() else None)
    truth = read_truth(folder / "truth.csv") if (folder / "truth.csv").exists() else None
    out = args.output or folder / "trial.mcap"
    result = export_mcap(db, out, args.run or (trial.run if trial else None), plan_tags(plan) if plan else None,
                         truth, trial.faults if trial else None, source="virtual trial")
    print(mcap_summary(result))
    return 0
