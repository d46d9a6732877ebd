"""``teleop-sweep``: a grid of virtual runs, on this machine's processes or on Dask distributed.

    teleop-sweep --grid G.yaml --out DIR [--backend local|dask] [--workers N] [--scheduler tcp://HOST:PORT]
    teleop-sweep --resume DIR [...]      # a sweep cut short: only the points it lacks

The grid file (docs/sweep.md)::

    base: config/scenarios/paper.yaml   # the scenario every point starts from
    duration_s: 20                      # optional: shorten each run
    master_config: config/master.yaml   # optional (these two are the defaults)
    slave_config: config/slave.yaml
    grid:                               # the product of these lists is swept
      scheme: [paper, tdpa, wave]       # control.scheme on both sides
      delay_ms: [0, 250, 500, 1000]     # the scenario's delay each way
      obstacles.0.stiffness: [500, 2000]   # any scenario key, dotted (list items by index)
      control.kp: [[300, 300, 300], [400, 400, 400]]   # a config key: both sides ...
      slave.control.kd: [[30, 30, 30]]  # ... or one side (master. / slave.)
      jitter_ms: [0, 5]                 # the delay lines' jitter, loss and seed
      loss: [0, 0.01]

Every point is one virtual run (``run_virtual``: the real cores and wire format) whose
YAML is written and read back by the project's strict readers, so a bad value fails that
point with the reader's message (file and field) while the rest go on. Writes
``DIR/results.csv`` (one row per point in grid order: the grid keys, ``error``, the
figures of merit, then ``wall_s``), ``DIR/results.json``, heatmaps and ``DIR/report.md``.
The same grid gives the same results.csv on every backend, wall times aside.  While the
sweep runs, results.csv gets a row as each point finishes: Ctrl-C (or SIGTERM) stops the
workers, keeps those rows and exits 130 (143); ``--resume DIR`` runs the rest.
"""

from __future__ import annotations

import argparse
import copy
import itertools
import math
import os
import sys
import time
from pathlib import Path


from ..settings.reader import EXIT_CONFIG, ConfigError, find, load_yaml, output_dir
from ..runtime.interrupts import Interrupted, catch_signals, ignore_signals
from .sweep_backends import GridError, run_dask, run_local
from .sweep_report import ResultsLog, heatmaps, read_done, write_report, write_results

RUN_KEYS = ("jitter_ms", "loss", "seed")          # arguments of run_virtual, not YAML
SCENARIO_TOP = ("name", "duration_s", "delay_ms", "startup_s", "operator", "obstacles", "model_error",
                "slave_start_deg")
SIDE_TOP = ("rate_hz", "control", "estimator", "model", "device", "network")
EXIT_FAILED_POINTS = 1
GRID_COPY = "grid.yaml"  # the grid, kept in the output directory for --resume
DEFAULT_SEED = 0  # the delay lines' seed of a point that names none (teleop-study --schemes too)


def read_grid(path: str) -> dict:
    """The grid file, checked: one line naming the file and the field on any error."""
    data = load_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(path, "(top)", "must be a mapping with base and grid")
    unknown = set(data) - {"base", "duration_s", "grid", "master_config", "slave_config"}
    if unknown:
        raise ConfigError(path, sorted(unknown)[0], "unknown key (known: base, duration_s, grid, master_config, "
                          "slave_config)")
    for key in ("base", "grid"):
        if key not in data:
            raise ConfigError(path, key, "missing")
    base = data["base"]
    if not isinstance(base, str) or not find(base).is_file():
        raise ConfigError(path, "base", f"must be a scenario file, got {base!r}")
    dur = data.get("duration_s")
    if dur is not None and (isinstance(dur, bool) or not isinstance(dur, (int, float)) or not 0 < dur <= 3600):
        raise ConfigError(path, "duration_s", f"must be a number of seconds in (0, 3600], got {dur!r}")
    grid = data["grid"]
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(path, "grid", "must map keys to lists of values")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(path, f"grid.{key}", f"must be a non-empty list, got {values!r}")
        head = str(key).split(".")[0]
        if not (key == "scheme" or key in RUN_KEYS or head in SCENARIO_TOP or head in SIDE_TOP
                or head in ("master", "slave")):
            raise ConfigError(path, f"grid.{key}", "is neither a scenario key, a config key (control., estimator., "
                              "model., device., network.; master./slave. for one side), scheme, nor one of "
                              + ", ".join(RUN_KEYS))
    for side in ("master_config", "slave_config"):
        p = data.get(side, f"config/{side.split('_')[0]}.yaml")
        if not find(p).is_file():
            raise ConfigError(path, side, f"{p} is not a file")
    return {"base": base, "duration_s": dur, "grid": grid, "path": path,
            "master_config": data.get("master_config", "config/master.yaml"),
            "slave_config": data.get("slave_config", "config/slave.yaml")}


def points(grid: dict) -> list[dict]:
    keys = list(grid["grid"])
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid["grid"][k] for k in keys))]


def _set(tree: dict, dotted: str, value) -> None:
    parts = dotted.split(".")
    node = tree
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def prepare(grid: dict) -> dict:
    """What every point needs, as data (a remote worker has no access to these files)."""
    return {"scenario": load_yaml(grid["base"]) or {}, "master": load_yaml(grid["master_config"]) or {},
            "slave": load_yaml(grid["slave_config"]) or {}, "duration_s": grid["duration_s"],
            "base": grid["base"], "master_config": grid["master_config"], "slave_config": grid["slave_config"]}


def run_point(shared: dict, point: dict) -> dict:
    """One virtual run; never raises: a failure is the row's ``error``."""
    t0 = time.perf_counter()
    try:
        row = _run(shared, point)
        row["error"] = ""
    except Exception as exc:  # recorded with the point, the sweep goes on
        row = {"error": f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]}
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def _run(shared: dict, point: dict) -> dict:
    return metrics(run_summary(shared, point))


def run_summary(shared: dict, point: dict) -> dict:
    """The point's virtual run and its summary (``run_virtual``'s); raises on a bad point.
    ``teleop-study --schemes`` runs its points through this too (one runner, one seed
    policy: the point's ``seed``, else ``DEFAULT_SEED``)."""
    from ..settings import scenario_from_dict, side_config_from_dict
    from .virtual import run_virtual
    sc, cfg = copy.deepcopy(shared["scenario"]), {r: copy.deepcopy(shared[r]) for r in ("master", "slave")}
    if shared["duration_s"] is not None:
        sc["duration_s"] = shared["duration_s"]
    run_args = {}
    for key, value in point.items():
        if key == "scheme":
            for r in cfg:
                cfg[r].setdefault("control", {})["scheme"] = value
        elif key in RUN_KEYS:
            run_args[key] = value
        elif key.split(".")[0] in ("master", "slave"):
            _set(cfg[key.split(".")[0]], key.split(".", 1)[1], value)
        elif key.split(".")[0] in SIDE_TOP:
            for r in cfg:
                _set(cfg[r], key, value)
        else:
            _set(sc, key, value)
    # the point's settings straight from the mappings (no file in between); an error names the
    # base scenario file or the side's config, as the user knows them
    scenario = scenario_from_dict(sc, source=shared["base"])
    m = side_config_from_dict(cfg["master"], "master", source=shared.get("master_config", "master config"))
    s = side_config_from_dict(cfg["slave"], "slave", source=shared.get("slave_config", "slave config"))
    res = run_virtual(scenario, m, s, jitter_ms=float(run_args.get("jitter_ms", 0.0)),
                      loss=float(run_args.get("loss", 0.0)), seed=int(run_args.get("seed", DEFAULT_SEED)))
    return res.summary


def metrics(summary: dict) -> dict:
    sch, cq = summary["scheme"], summary["contact_quality"]
    pe = sch["position_error_rad"]
    gap = sch["drift_after_contact_rad"]
    t_e = [ep["t_e_s"] for j in summary["joints"].values() for ep in j["episodes"]]
    out = {"energy_generated_j": min(sch["energy_generated_j"].values()),
           "energy_final_master_j": sch["energy_final_j"]["master_port"],
           "energy_final_slave_j": sch["energy_final_j"]["slave_port"],
           "gap_after_contact_deg": None if gap is None else round(math.degrees(max(gap)), 5),
           "peak_env_torque_nm": sch["peak_env_torque_nm"],
           "transparency_misfit": sch["transparency"]["misfit"], "transparency_gain": sch["transparency"]["gain"],
           "chatter_slave_rms_nm": cq.get("chatter_slave_nm", {}).get("rms"),
           "peak_force_n": cq.get("peak_force_n"), "max_penetration_mm": cq.get("max_penetration_mm"),
           "contacts": len(summary["contacts"]), "t_e_max_s": round(max(t_e), 5) if t_e else None,
           "faults": len(summary["faults"]),
           # the trace's audit (energy_audit): what the controllers and channel put into the devices
           "energy_into_devices_j": sch["audit"]["energy_in_max_j"], "master_jumps": sch["audit"]["chatter_ticks"]}
    for j in (1, 2, 3):
        for where in ("free", "contact"):
            v = pe[f"joint{j}"][f"{where}_rms"]
            out[f"{where}_error_deg_j{j}"] = None if v is None else round(math.degrees(v), 5)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", help="grid YAML (docs/sweep.md); with --resume, the grid.yaml kept in DIR by default")
    p.add_argument("--out", help="output directory: results.csv (a row as each point finishes), heatmaps, report.md")
    p.add_argument("--resume", metavar="DIR", help="a sweep's directory, cut short (Ctrl-C, a kill): run only the "
                   "points its results.csv does not hold, then write everything as a whole sweep does")
    p.add_argument("--backend", choices=("local", "dask"), default="local")
    p.add_argument("--workers", type=int, default=None, help="processes or Dask workers (default: the CPUs)")
    p.add_argument("--scheduler", help="with --backend dask: an existing cluster's scheduler, tcp://HOST:PORT "
                   "(default: a LocalCluster of --workers)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="no heatmaps")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with catch_signals():
            return _sweep(args)
    except Interrupted as exc:  # before any point ran (the grid, the cluster's start)
        print(f"teleop-sweep: interrupted ({exc.name}) before any point finished", file=sys.stderr)
        return exc.exit_code


def _sweep(args) -> int:
    if args.grid is None and args.resume is None:
        print("teleop-sweep: --grid is required (or --resume DIR, a sweep's directory)", file=sys.stderr)
        return EXIT_CONFIG
    if args.out is None and args.resume is None:
        print("teleop-sweep: --out is required (or --resume DIR)", file=sys.stderr)
        return EXIT_CONFIG
    if args.out is not None and args.resume is not None and Path(args.out) != Path(args.resume):
        print("teleop-sweep: --out and --resume name two directories; --resume DIR writes into DIR", file=sys.stderr)
        return EXIT_CONFIG
    if args.workers is not None and args.workers < 1:
        print(f"teleop-sweep: --workers must be at least 1, got {args.workers}", file=sys.stderr)
        return EXIT_CONFIG
    if args.scheduler and args.backend != "dask":
        print("teleop-sweep: --scheduler needs --backend dask", file=sys.stderr)
        return EXIT_CONFIG
    try:
        if args.resume is not None:
            out = Path(args.resume)
            grid_file = args.grid or str(out / GRID_COPY)
            if not (out / "results.csv").is_file():
                raise ConfigError(str(out / "results.csv"), "(file)", "not found: --resume takes the directory of "
                                  "a sweep that was started (its --out)")
            grid = read_grid(grid_file)
        else:
            grid = read_grid(args.grid)
            out = output_dir(args.out)
        pts = points(grid)
        keys = list(grid["grid"])
        done = read_done(out, keys, pts) if args.resume is not None else {}
        _keep_grid(grid["path"], out / GRID_COPY)
    except ConfigError as exc:
        print(f"teleop-sweep: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except OSError as exc:
        print(f"teleop-sweep: cannot write into {out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_CONFIG
    todo = [i for i in range(len(pts)) if i not in done]
    workers = args.workers or max(1, min(len(todo), os.cpu_count() or 1))

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)
    if done:
        log(f"resuming {out}: {len(done)} of {len(pts)} points done, {len(todo)} to run")
    rows: dict[int, dict] = dict(done)
    results = ResultsLog(out, keys, [(pts[i], rows[i]) for i in sorted(done)])

    def on_row(i: int, row: dict) -> None:
        rows[i] = row
        results.add(pts[i], row)
    shared = prepare(grid)
    t0 = time.perf_counter()
    try:
        if todo and args.backend == "local":
            run_local(run_point, shared, pts, todo, workers, args.quiet, log, on_row)
        elif todo:
            run_dask(run_point, shared, pts, todo, workers, args.scheduler, args.quiet, log, on_row)
    except Interrupted as exc:
        results.close()
        print(f"teleop-sweep: interrupted ({exc.name}): {len(rows)} of {len(pts)} points in {out / 'results.csv'}; "
              f"teleop-sweep --resume {out} runs the other {len(pts) - len(rows)}", file=sys.stderr)
        return exc.exit_code
    except GridError as exc:
        print(f"teleop-sweep: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except OSError as exc:  # an unreachable scheduler
        print(f"teleop-sweep: cannot reach the Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    finally:
        results.close()
    wall = time.perf_counter() - t0
    ignore_signals()  # complete: the files are written whole, a late Ctrl-C waits for them
    ordered = [rows[i] for i in range(len(pts))]
    write_results(out, keys, pts, ordered)
    figures = [] if args.no_figures else heatmaps(out, keys, pts, ordered)
    write_report(out, grid, keys, pts, ordered, figures, args.backend, wall, workers)
    failed = sum(1 for r in ordered if r.get("error"))
    log(f"{len(todo)} points in {wall:.1f} s ({60.0 * len(todo) / max(wall, 1e-9):.1f} per minute), {failed} failed; "
        f"wrote {out / 'results.csv'}")
    return EXIT_FAILED_POINTS if failed else 0


def _keep_grid(src: str, dst: Path) -> None:
    """The grid file beside the results: ``--resume DIR`` reads it from there."""
    if dst.exists() and os.path.samefile(src, dst):
        return
    dst.write_bytes(Path(src).read_bytes())


if __name__ == "__main__":
    sys.exit(main())
