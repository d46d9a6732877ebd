"""Layer 4, the runtime: the asyncio daemon around a side (``daemon``: socket, timer,
signals), OS tuning for the control loop (``ostune``), telemetry (``telemetry``: the
status line, the status file, the summary), the trace recorder and its writer process
(``recorder``), the kernel periodic timer (``timerfd``), fixed-bin histograms and the
container healthcheck (``health``)."""
