# The delay experiment of the paper on two containers:
#   docker compose up                  # no added delay
#   DELAY_MS=500 docker compose up     # 500 ms each way
# Traces and summaries land in ./out/compose/ on the host.
# The daemons listen on 0.0.0.0 inside a compose network that only these two containers
# join, so they run with --insecure (no pre-shared key); between real hosts use --key-file.
# SYS_NICE lets the control loops run under SCHED_FIFO (network.rt_priority) where the
# host's container runtime allows real-time scheduling; elsewhere they log it and run as
# ordinary processes.
services:
  slave:
    build: .
    command: ["teleop-slave", "--config", "config/slave.yaml", "--scenario", "config/scenarios/paper.yaml",
              "--listen", "0.0.0.0:47002", "--peer", "master:47001", "--delay-ms", "${DELAY_MS:-0}",
              "--duration", "${DURATION_S:-50}", "--record", "/out/slave.csv", "--summary-json", "/out/slave.json",
              "--status-file", "/out/slave.status.json", "--insecure"]
    volumes:
      - ./out/compose:/out
    networks: [teleop]
    cap_add: [SYS_NICE]
    healthcheck:
      test: ["CMD", "python", "-m", "common.runtime.health", "/out/slave.status.json", "--max-age", "3"]
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 5s

  master:
    build: .
    command: ["teleop-master", "--config", "config/master.yaml", "--scenario", "config/scenarios/paper.yaml",
              "--listen", "0.0.0.0:47001", "--peer", "slave:47002", "--delay-ms", "${DELAY_MS:-0}",
              "--duration", "${DURATION_S:-50}", "--record", "/out/master.csv", "--summary-json", "/out/master.json",
              "--status-file", "/out/master.status.json", "--insecure"]
    volumes:
      - ./out/compose:/out
    networks: [teleop]
    cap_add: [SYS_NICE]
    healthcheck:
      test: ["CMD", "python", "-m", "common.runtime.health", "/out/master.status.json", "--max-age", "3"]
      interval: 5s
      timeout: 3s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 5s

networks:
  teleop: {}
