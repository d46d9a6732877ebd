"""The ``spec`` of a daemon's trace writer process (``recorder.TraceRecorder``): what it makes
of the rows the loop packs (CSV or MCAP, the run's metadata, the obstacles in 3D, the live
view's port), from the daemon's side, configuration and run options."""

from __future__ import annotations


def daemon_spec(side, cfg, net, run) -> dict:
    """What a daemon's writer process makes of its rows (``TraceRecorder``'s ``spec``): CSV or
    MCAP by the ``--record`` path, the run's metadata, the obstacles in 3D (the simulated
    slave knows them), the live view's port."""
    role = side.role
    spec = {"kind": "mcap" if (run.record or "").endswith(".mcap") else "csv", "role": role,
            "columns": list(side.COLUMNS),
            "thresholds": list(cfg.thresholds.eps) if role == "master" else [0.0, 0.0, 0.0],
            "metadata": {"run": {"role": role, "config": cfg.path, "rate_hz": cfg.rate_hz,
                                 "listen": f"{net.listen[0]}:{net.listen[1]}", "peer": f"{net.peer[0]}:{net.peer[1]}",
                                 "injected": net.faults.as_dict(), "clock": "CLOCK_MONOTONIC"}}}
    truth = side.device.truth
    scene = truth.scene() if truth is not None else []
    if scene:
        from .mcap_trace import scene_entities
        spec["scene"] = scene_entities(scene, role)
    if run.foxglove_port:  # the live view, served by the writer process, off the loop
        spec["foxglove_port"] = run.foxglove_port
        spec["no_file"] = run.record is None
    return spec
