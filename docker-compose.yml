# The delay experiment of the paper on two containers, from start to figures:
#   docker compose up                  # no added delay    (or: docker-compose up)
#   DELAY_MS=500 docker compose up     # 500 ms each way
#   make compose                       # the same, then checks every exit code
# The slave and the master run DURATION_S seconds (default 50) and exit 0; then `report`
# merges their traces into ./out/compose/: trace.csv, summary.json, joint1-3.png (what
# `make demo` leaves in out/demo/), beside each daemon's own CSV, summary and status file.
# The daemons listen on 0.0.0.0 inside a compose network that only these containers join,
# so they run with --insecure (no pre-shared key); between real hosts use --key-file.
# Real-time scheduling (SCHED_FIFO) in the containers needs CAP_SYS_NICE (granted below)
# and, on cgroup v1 hosts, a real-time budget: dockerd started with --cpu-rt-runtime
# (e.g. 950000) and CPU_RT_RUNTIME (a duration, e.g. 400ms of each second) per container.  Left at 0ms, the
# budget is not asked for and the loops run as ordinary processes (they log it).
# docs/performance.md has the missed ticks with and without it.
# The watchdog (LINK_TIMEOUT_MS) defaults to 100 ms here, not the daemons' 25 ms: without a
# real-time budget a container's loop stalls for up to 60 ms now and then (measured), and a
# stall of the peer is silence for the watchdog.  With the budget, 25 ms holds.
x-daemon: &daemon
  build: .
  image: omni-teleop:latest
  volumes:
    - ${OUT_DIR:-./out/compose}:/out
  networks: [teleop]
  cap_add: [SYS_NICE]
  cpu_rt_runtime: ${CPU_RT_RUNTIME:-0ms}
  stop_signal: SIGTERM
  stop_grace_period: 5s

services:
  slave:
    <<: *daemon
    command: ["teleop-slave", "--config", "config/slave.yaml", "--scenario", "${SCENARIO:-config/scenarios/paper.yaml}",
              "--listen", "0.0.0.0:47002", "--peer", "master:47001", "--delay-ms", "${DELAY_MS:-0}",
              "--link-timeout-ms", "${LINK_TIMEOUT_MS:-100}",
              "--duration", "${DURATION_S:-50}", "--record", "/out/slave.csv", "--summary-json", "/out/slave.json",
              "--status-file", "/out/slave.status.json", "--insecure"]
    healthcheck:
      test: ["CMD", "python", "-m", "common.runtime.health", "/out/slave.status.json", "--max-age", "3"]
      interval: 2s
      timeout: 3s
      retries: 3
      start_period: 10s

  master:
    <<: *daemon
    command: ["teleop-master", "--config", "config/master.yaml", "--scenario", "${SCENARIO:-config/scenarios/paper.yaml}",
              "--listen", "0.0.0.0:47001", "--peer", "slave:47002", "--delay-ms", "${DELAY_MS:-0}",
              "--link-timeout-ms", "${LINK_TIMEOUT_MS:-100}",
              "--duration", "${DURATION_S:-50}", "--record", "/out/master.csv", "--summary-json", "/out/master.json",
              "--status-file", "/out/master.status.json", "--insecure"]
    healthcheck:
      test: ["CMD", "python", "-m", "common.runtime.health", "/out/master.status.json", "--max-age", "3"]
      interval: 2s
      timeout: 3s
      retries: 3
      start_period: 10s

  report:
    build: .
    image: omni-teleop:latest
    depends_on:
      slave:
        condition: service_completed_successfully
      master:
        condition: service_completed_successfully
    command: ["teleop-report", "/out", "--scenario", "${SCENARIO:-config/scenarios/paper.yaml}",
              "--master-config", "config/master.yaml"]
    volumes:
      - ${OUT_DIR:-./out/compose}:/out
    network_mode: none

networks:
  teleop: {}
