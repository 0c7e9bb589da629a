"""`harvester nest …`: serve the nest, manage its principals and runs, export a run's log.

The web framework is imported only by `serve` and `openapi`, so the rest of the CLI works
without the host extra installed.
"""

from __future__ import annotations

import argparse
import gc
import json
import re
import ssl
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from harvester_common.bounds import check_port_free
from harvester_common.errors import UserError
from harvester_common.params import BY_NAME
from harvester_common.storage import write_text_atomic
from harvester_common.units import ARENA_M, TICK_S
from sim.strategy import load_strategy

from . import db, principals, records
from .db import check_intact
from .errors import NestError
from .export import export_run, render_export
from .scene import export_mcap, summary
from .serving import KEEP_ALIVE, connection_budget, guarded_protocol

DEFAULT_DB = Path("runs/nest.db")


def register(sub: argparse._SubParsersAction, prog: str | None = None) -> None:
    """Adds `nest` and its commands to sub; prog: how the usage names the nest's command when it
    is not `harvester nest` (python -m host.nest)."""
    nest = sub.add_parser("nest", help="the nest server: pheromones, read-once tags, telemetry, dashboard",
                          description="The nest server and its operator commands (host/nest/README.md).",
                          **({"prog": prog} if prog else {}))
    nsub = nest.add_subparsers(dest="nest_command", metavar="NEST_COMMAND", required=True)

    def with_db(p):
        p.add_argument("--db", type=Path, default=DEFAULT_DB,
                       help=f"the nest's SQLite database file (default {DEFAULT_DB})")
        return p

    p = with_db(nsub.add_parser("serve", help="run the nest server (HTTP/JSON API and dashboard)"))
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; "
                                                        "0.0.0.0 for the robots' network)")
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765)")
    p.add_argument("--open-view", action="store_true",
                   help="let anyone read the dashboard and views without a viewer token")
    p.add_argument("--max-body", type=int, default=1 << 20, metavar="BYTES",
                   help="largest request body accepted (default 1 MiB); larger gets 413")
    p.add_argument("--tls-cert", type=Path, metavar="PEM",
                   help="serve HTTPS with this certificate (chain) file, so tokens never cross "
                        "the robots' network in clear text; needs --tls-key")
    p.add_argument("--tls-key", type=Path, metavar="PEM", help="the certificate's private key")
    p.add_argument("--loop", choices=("auto", "asyncio", "uvloop"), default="auto",
                   help="event loop (default auto: uvloop when installed)")
    p.add_argument("--http", choices=("auto", "h11", "httptools"), default="auto",
                   help="HTTP parser (default auto: httptools when installed)")
    p.add_argument("--request-timeout", type=float, default=5.0, metavar="S",
                   help="a request must arrive whole within S seconds, or its connection is closed (default 5)")
    p.add_argument("--max-connections", type=int, default=2048, metavar="N",
                   help="open connections at most (default 2048, fewer if the open-file limit is lower); "
                        "one more closes the oldest one still waiting for its request")
    p.set_defaults(func=cmd_serve)

    for role in ("robot", "operator", "viewer"):
        article = "an" if role == "operator" else "a"
        p = with_db(nsub.add_parser(f"add-{role}", help=f"add {article} {role} and print its token once"))
        p.add_argument("name", help="1-64 letters, digits, '_', '.', '-'")
        p.set_defaults(func=cmd_add, role=role)

    p = with_db(nsub.add_parser("revoke", help="revoke a principal's token (a running server refuses it within 1 s)"))
    p.add_argument("name")
    p.set_defaults(func=cmd_revoke)

    p = with_db(nsub.add_parser("principals", help="list robots, operators and viewers"))
    p.set_defaults(func=cmd_principals)

    p = with_db(nsub.add_parser("runs", help="list the runs"))
    p.set_defaults(func=cmd_runs)

    p = with_db(nsub.add_parser("start-run", help="start a run (the API's POST /api/v1/runs)"))
    p.add_argument("name")
    p.add_argument("--distribution", help="the tags' distribution (default: the one the --strategy was evolved "
                                          "for, else unspecified)")
    p.add_argument("--strategy", type=Path, help="strategy.json whose parameters the robots run; the run takes "
                                                 "its conditions (distribution, robots, error) from it")
    decay = BY_NAME["rate_pheromone_decay"]
    p.add_argument(decay.cli_option, type=float,
                   help=f"{decay.symbol} per tick, when the robots run their own parameters")
    p.add_argument("--arena", type=float, nargs=2, default=(ARENA_M, ARENA_M), metavar=("WIDTH_M", "HEIGHT_M"))
    p.add_argument("--tick-seconds", type=float, default=TICK_S)
    p.add_argument("--seed", type=int, default=0,
                   help="the run's seed, from which the server draws its pheromone choices (default 0)")
    p.set_defaults(func=checked_start_run)

    p = with_db(nsub.add_parser("stop-run", help="stop a run"))
    p.add_argument("name")
    p.set_defaults(func=cmd_stop_run)

    p = with_db(nsub.add_parser("export", help="write a run's full log as CSV and JSON lines, or as one MCAP file "
                                               "for Foxglove (--format mcap)"))
    p.add_argument("run", help="the run's name")
    p.add_argument("--format", choices=("csv", "mcap"), default="csv",
                   help="csv: a folder of CSV, JSON lines and the trace (default); mcap: one MCAP file of Foxglove's "
                        "well-known schemas (README: the trial in Foxglove)")
    p.add_argument("-o", "--output", type=Path, help="output directory (default runs/nest-export/RUN); with --format "
                                                     "mcap the file (default runs/nest-export/RUN.mcap)")
    p.add_argument("--png", action="store_true",
                   help="also draw the run with the simulator's picture of an hour (run.png)")
    p.add_argument("--plan", type=Path, help="with --format mcap: the plan.csv the tags were laid from, so the file "
                                             "shows the unread tags too (without it: the tags read, where read)")
    p.set_defaults(func=cmd_export)

    p = nsub.add_parser("openapi", help="write the API's OpenAPI schema (JSON)")
    p.add_argument("-o", "--output", type=Path, help="file to write (default: standard output)")
    p.set_defaults(func=cmd_openapi)


def open_db(path: Path, create: bool = True):
    return db.connect(path, create=create)


def cmd_serve(args) -> int:
    if not 0 < args.port < 65536:
        raise UserError(f"--port {args.port} is not a TCP port")
    if args.max_body < 1024:
        raise UserError("--max-body must be at least 1024 bytes")
    if (args.tls_cert is None) != (args.tls_key is None):
        raise UserError("--tls-cert and --tls-key go together")
    for path in (args.tls_cert, args.tls_key):
        if path is not None and not path.is_file():
            raise UserError(f"{path}: no such file")
    if args.tls_cert is not None:
        try:  # what uvicorn would do at start, where a bad file is a traceback
            ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(args.tls_cert, args.tls_key)
        except (ssl.SSLError, OSError) as exc:
            raise UserError(f"--tls-cert {args.tls_cert} / --tls-key {args.tls_key}: not a usable "
                            f"certificate and key (PEM): {exc}") from None
    if not (0.1 <= args.request_timeout <= 3600):  # NaN fails too
        raise UserError("--request-timeout must be between 0.1 and 3600 seconds")
    if args.max_connections < 16:
        raise UserError("--max-connections must be at least 16")
    check_port_free(args.port, args.host)  # a busy port is one line before the database is touched
    try:
        import uvicorn  # heavy: uvicorn, to serve

        from .app import create_app  # heavy: FastAPI and pydantic, to serve
    except ImportError as exc:
        raise UserError(f"the nest server needs the host extra (pip install -e .[host]): {exc}") from None
    conn = open_db(args.db)  # fail here, plainly, on a bad file
    try:
        check_intact(conn, args.db)
    finally:
        conn.close()
    app = create_app(args.db, open_view=args.open_view, max_body=args.max_body)
    protocol = guarded_protocol(args.http, args.request_timeout, connection_budget(args.max_connections))
    settle_memory()
    scheme = "https" if args.tls_cert else "http"
    print(f"nest: serving {args.db} on {scheme}://{args.host}:{args.port} "
          f"(dashboard /dashboard, API docs /docs){' with open view' if args.open_view else ''}",
          flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning", access_log=False,
                proxy_headers=False, loop=args.loop, http=protocol, timeout_keep_alive=KEEP_ALIVE,
                timeout_graceful_shutdown=5,
                ssl_certfile=args.tls_cert and str(args.tls_cert),
                ssl_keyfile=args.tls_key and str(args.tls_key))
    return 0


def settle_memory() -> None:
    """Warms the compiled decision rules, then moves everything alive so far (the frameworks,
    numba, numpy: hundreds of thousands of objects) out of the garbage collector's sight.

    Without this a full collection under load walked all of them and paused the server for
    up to a quarter of a second (measured with 768 robots), which was the whole p99 latency.
    """
    # heavy: the shared rules compile with numba, warmed here before serving
    from harvester_common.rules import pheromone_lifetime, pheromone_strength, weighted_choice
    pheromone_strength(0.1, 1.0)
    pheromone_lifetime(0.1)
    weighted_choice(np.ones(2), 2, 0.5)
    gc.collect()
    gc.freeze()
    # Fewer, cheaper collections: requests make short-lived objects, few of them cyclic.
    gc.set_threshold(50_000, 50, 100)


def cmd_add(args) -> int:
    principals.check_name(args.name)  # before the database file is made
    conn = open_db(args.db)
    conn.execute("BEGIN IMMEDIATE")
    try:
        token = principals.add(conn, args.name, args.role)
        conn.execute("COMMIT")
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    print(f"{args.role} {args.name}: token {token}")
    print("(shown once: only its hash is stored)")
    return 0


def cmd_revoke(args) -> int:
    conn = open_db(args.db, create=False)
    principals.revoke(conn, args.name)
    print(f"revoked {args.name}")
    return 0


def cmd_principals(args) -> int:
    rows = principals.listing(open_db(args.db, create=False))
    for r in rows:
        print(f"{r['role']:9} {r['name']:24} created {r['created_at']}"
              + (f"  REVOKED {r['revoked_at']}" if r["revoked_at"] else ""))
    if not rows:
        print("no principals yet: add one with `harvester nest add-operator NAME`")
    return 0


def cmd_runs(args) -> int:
    from . import store  # heavy: the store takes the shared rules (numba)
    now = time.time()
    runs = store.list_runs(open_db(args.db, create=False))
    for r in runs:
        j = r.to_json(now)
        print(f"{j['name']:24} {j['status']:8} started {j['started_at']}  tick {j['tick']:.1f}  "
              f"{j['distribution']}  λ_pd={j['rate_pheromone_decay']:g}")
    if not runs:
        print("no runs yet")
    return 0


def in_transaction(conn, fn):
    conn.execute("BEGIN IMMEDIATE")
    try:
        result = fn()
        conn.execute("COMMIT")
        return result
    except NestError as exc:
        conn.execute("ROLLBACK")
        raise UserError(exc.detail) from None
    except BaseException:
        conn.execute("ROLLBACK")
        raise


def cmd_start_run(args) -> int:
    from . import store  # heavy: the store takes the shared rules (numba)
    principals.check_name(args.name, "run name")
    parameters, distribution, notes = None, args.distribution, ""
    if args.strategy:
        strategy = load_strategy(args.strategy)
        parameters = strategy.parameters
        c = strategy.conditions
        evolved = str(c.get("distribution", ""))
        if distribution is None and re.fullmatch(r"[a-z0-9_]{1,32}", evolved):
            distribution = evolved  # the conditions the strategy was evolved for
        notes = (f"strategy {strategy.hash} from {args.strategy.name}, evolved for {evolved or '?'}, "
                 f"{c.get('robots', '?')} robots, error {c.get('error', '?')}, information {c.get('information', '?')}")
    run = in_transaction(conn := open_db(args.db), lambda: store.start_run(
        conn, time.time(), name=args.name, started_by="cli", distribution=distribution or "unspecified",
        parameters=parameters, rate_pheromone_decay=args.rate_pheromone_decay,
        arena={"width_m": args.arena[0], "height_m": args.arena[1]},
        tick_seconds=args.tick_seconds, seed=args.seed, notes=notes[:2000]))
    print(f"run {run.name} started (distribution {run.distribution}, λ_pd = {run.rate_pheromone_decay:g} per tick)")
    return 0


def checked_start_run(args) -> int:
    """start-run, after the API's own model has checked its options."""
    fields = {"name": args.name, "rate_pheromone_decay": args.rate_pheromone_decay,
              "arena": {"width_m": args.arena[0], "height_m": args.arena[1]},
              "tick_seconds": args.tick_seconds, "seed": args.seed}
    if args.distribution is not None:
        fields["distribution"] = args.distribution
    check_new_run(fields)
    return cmd_start_run(args)


def check_new_run(fields: dict) -> None:
    """The API's own model (POST /api/v1/runs) checks what start-run is given, so the CLI takes
    nothing the API would refuse; a refusal names the option."""
    from pydantic import ValidationError  # heavy: pydantic, the API model

    from .models import NewRun
    try:
        NewRun.model_validate(fields)
    except ValidationError as exc:
        e = exc.errors()[0]
        msg = e["msg"].removeprefix("Value error, ")
        # A field's own check has a loc; the model-wide one (NaN, surrogates) names it in msg.
        field = str(e["loc"][0]) if e["loc"] else msg.split(":", 1)[0].split(".", 1)[0].split("[", 1)[0]
        option = {"name": "the run name", "parameters": "--strategy"}.get(
            field, "--" + field.replace("_", "-"))
        raise UserError(f"{option}: {msg}") from None


def cmd_stop_run(args) -> int:
    from . import store  # heavy: the store takes the shared rules (numba)
    conn = open_db(args.db, create=False)
    run = in_transaction(conn, lambda: store.stop_run(conn, time.time(), args.name))
    print(f"run {run.name} stopped at tick {run.tick(time.time()):.1f}")
    return 0


def cmd_export(args) -> int:
    if args.format == "mcap":
        return cmd_export_mcap(args)
    if args.plan is not None:
        raise UserError("--plan goes with --format mcap")
    out = args.output or Path("runs/nest-export") / args.run
    conn = records.open_readonly(args.db)
    try:
        written = export_run(conn, args.run, out, where=args.db)
    finally:
        conn.close()
    if args.png:
        render_export(out, out / "run.png")
        written.append(out / "run.png")
    for path in written:
        print(f"wrote {path}")
    return 0


def take_plan_reader(sub: argparse._SubParsersAction, plan_tags: Callable[[Path], list]) -> None:
    """Gives `nest export --format mcap --plan` its reader of a plan's tags (host.plan.layout.plan_tags).
    The plan stands above the nest (its tags' ids and sheet are the robot's, whose client is built on
    the nest), so the nest does not import it: the entry points that build the command line hand it
    over (host/cli.py, host/nest/__main__.py)."""
    sub.choices["nest"].set_defaults(plan_tags=plan_tags)


def cmd_export_mcap(args) -> int:
    if args.png:
        raise UserError("--png goes with --format csv")
    tags = None
    if args.plan is not None:
        read = getattr(args, "plan_tags", None)
        if read is None:  # a parser built from register() alone, without take_plan_reader
            raise UserError("--plan: this command line was built without the plan's reader")
        tags = read(args.plan)
    out = args.output or Path("runs/nest-export") / f"{args.run}.mcap"
    print(summary(export_mcap(args.db, out, args.run, tags, source="nest")))
    return 0


def cmd_openapi(args) -> int:
    from .app import create_app  # heavy: FastAPI and pydantic, for the schema
    with tempfile.TemporaryDirectory() as tmp:  # the schema does not depend on the data
        schema = create_app(Path(tmp) / "schema.db").openapi()
    text = json.dumps(schema, indent=2, ensure_ascii=False) + "\n"
    if args.output:
        write_text_atomic(args.output, text)
        print(f"wrote {args.output}")
    else:
        print(text, end="")
    return 0
