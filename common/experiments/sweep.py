"""``teleop-sweep``: a grid of virtual runs, on this machine's processes or on Dask distributed.

    teleop-sweep --grid G.yaml --out DIR [--backend local|dask] [--workers N] [--scheduler tcp://HOST:PORT]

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
The same grid gives the same results.csv on every backend, wall times aside.
"""

from __future__ import annotations

import argparse
import copy
import itertools
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

from ..settings.reader import EXIT_CONFIG, ConfigError, load_yaml, output_dir
from .sweep_report import heatmaps, write_report, write_results

RUN_KEYS = ("jitter_ms", "loss", "seed")          # arguments of run_virtual, not YAML
SCENARIO_TOP = ("name", "duration_s", "delay_ms", "startup_s", "operator", "obstacles", "model_error",
                "slave_start_deg")
SIDE_TOP = ("rate_hz", "control", "estimator", "model", "device", "network")
EXIT_FAILED_POINTS = 1


class GridError(Exception):
    pass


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
    if not isinstance(base, str) or not Path(base).is_file():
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
        if not Path(p).is_file():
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
            "base": grid["base"]}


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
    from ..settings import load_scenario, load_side_config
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
    with tempfile.TemporaryDirectory(prefix="teleop-sweep-") as tmp:
        paths = {}
        for name, tree in (("scenario", sc), ("master", cfg["master"]), ("slave", cfg["slave"])):
            paths[name] = os.path.join(tmp, f"{name}.yaml")
            with open(paths[name], "w") as f:
                yaml.safe_dump(tree, f)
        try:
            scenario = load_scenario(paths["scenario"])
            m = load_side_config(paths["master"], "master")
            s = load_side_config(paths["slave"], "slave")
        except ConfigError as exc:  # name the point's file as the user knows it, not the temporary one
            where = {paths["scenario"]: shared["base"], paths["master"]: "master config",
                     paths["slave"]: "slave config"}.get(exc.path, exc.path)
            raise ConfigError(where, exc.field, exc.message) from None
        res = run_virtual(scenario, m, s, jitter_ms=float(run_args.get("jitter_ms", 0.0)),
                          loss=float(run_args.get("loss", 0.0)), seed=int(run_args.get("seed", 0)))
    return metrics(res.summary)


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
           "faults": len(summary["faults"])}
    for j in (1, 2, 3):
        for where in ("free", "contact"):
            v = pe[f"joint{j}"][f"{where}_rms"]
            out[f"{where}_error_deg_j{j}"] = None if v is None else round(math.degrees(v), 5)
    return out


# -- backends ------------------------------------------------------------------------------

def _bar(total: int, quiet: bool):
    if quiet or not sys.stderr.isatty():
        return None
    from .progress import terminal_bar
    return terminal_bar(total, unit="point", desc="sweep")


def _done(i: int, n: int, pt: dict, row: dict, bar, log) -> None:
    if bar is not None:
        bar.update(1)
    else:
        log(f"[{i}/{n}] {json.dumps(pt)}: {row['error'] or 'ok'} ({row['wall_s']:.1f} s)")


def run_local(shared, pts, workers, quiet, log) -> list[dict]:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    rows: list[dict | None] = [None] * len(pts)
    bar = _bar(len(pts), quiet)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = {pool.submit(run_point, shared, p): i for i, p in enumerate(pts)}
        for k, fut in enumerate(as_completed(futs), 1):
            i = futs[fut]
            rows[i] = fut.result()
            _done(k, len(pts), pts[i], rows[i], bar, log)
    if bar is not None:
        bar.close()
    return rows  # type: ignore[return-value]


def run_dask(shared, pts, workers, scheduler, quiet, log) -> list[dict]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise GridError("--backend dask needs Dask distributed: pip install 'omni-teleop[sweep]' "
                        "(or pip install distributed)") from None
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="20s")
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        log(f"dask: {len(client.scheduler_info()['workers'])} workers at {client.scheduler.address}")
        remote = client.scatter(shared, broadcast=True)
        futs = client.map(run_point, [remote] * len(pts), pts, pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        rows: list[dict | None] = [None] * len(pts)
        bar = _bar(len(pts), quiet)
        for k, fut in enumerate(as_completed(futs), 1):
            i = index[fut.key]
            try:
                rows[i] = fut.result()
            except Exception as exc:  # a worker lost with the point on it
                rows[i] = {"error": f"{type(exc).__name__}: {exc}"[:500], "wall_s": 0.0}
            _done(k, len(pts), pts[i], rows[i], bar, log)
        if bar is not None:
            bar.close()
        return rows  # type: ignore[return-value]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--grid", required=True, help="grid YAML (docs/sweep.md)")
    p.add_argument("--out", required=True, help="output directory: results.csv, heatmaps, report.md")
    p.add_argument("--backend", choices=("local", "dask"), default="local")
    p.add_argument("--workers", type=int, default=None, help="processes or Dask workers (default: the CPUs)")
    p.add_argument("--scheduler", help="with --backend dask: an existing cluster's scheduler, tcp://HOST:PORT "
                   "(default: a LocalCluster of --workers)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="no heatmaps")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print(f"teleop-sweep: --workers must be at least 1, got {args.workers}", file=sys.stderr)
        return EXIT_CONFIG
    if args.scheduler and args.backend != "dask":
        print("teleop-sweep: --scheduler needs --backend dask", file=sys.stderr)
        return EXIT_CONFIG
    try:
        grid = read_grid(args.grid)
        out = output_dir(args.out)
    except ConfigError as exc:
        print(f"teleop-sweep: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    pts = points(grid)
    keys = list(grid["grid"])
    workers = args.workers or min(len(pts), os.cpu_count() or 1)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)
    shared = prepare(grid)
    t0 = time.perf_counter()
    try:
        if args.backend == "local":
            rows = run_local(shared, pts, workers, args.quiet, log)
        else:
            rows = run_dask(shared, pts, workers, args.scheduler, args.quiet, log)
    except GridError as exc:
        print(f"teleop-sweep: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except OSError as exc:  # an unreachable scheduler
        print(f"teleop-sweep: cannot reach the Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    wall = time.perf_counter() - t0
    write_results(out, keys, pts, rows)
    figures = [] if args.no_figures else heatmaps(out, keys, pts, rows)
    write_report(out, grid, keys, pts, rows, figures, args.backend, wall, workers)
    failed = sum(1 for r in rows if r.get("error"))
    log(f"{len(pts)} points in {wall:.1f} s ({60.0 * len(pts) / wall:.1f} per minute), {failed} failed; wrote "
        f"{out / 'results.csv'}")
    return EXIT_FAILED_POINTS if failed else 0


if __name__ == "__main__":
    sys.exit(main())
