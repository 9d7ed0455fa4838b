# WindSAR services across containers. Multicast scouting does not cross Docker networks, so every service connects
# to the zenoh router explicitly (WINDSAR_ZENOH_CONNECT) and runs in client mode. The router is reachable on the
# compose network `windsar` and, from the host, on loopback only (127.0.0.1:7447); never on all interfaces.
# Across machines: set WINDSAR_ZENOH_USER / WINDSAR_ZENOH_PASSWORD (and on the router its user dictionary) and use
# tls/ endpoints with WINDSAR_ZENOH_TLS_* (docs/RUNNING.md); the services read them from the environment.
# Checked with `docker-compose config` (Debian's docker-compose 1.29.2); no Docker engine runs on the dev machines.
version: "3.8"

services:
  zenoh-router:
    image: eclipse/zenoh:1.10.2
    command: ["-l", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "127.0.0.1:7447:7447"
    networks: [windsar]
    restart: unless-stopped

  wind-server:
    build: .
    image: windsar:latest
    command: ["python", "-m", "wind_server", "serve", "--model", "surrogate"]
    environment:
      WINDSAR_ZENOH_MODE: client
      WINDSAR_ZENOH_CONNECT: tcp/zenoh-router:7447
      WINDSAR_ZENOH_SHM: "false"
      WINDSAR_ZENOH_USER: ${WINDSAR_ZENOH_USER:-}
      WINDSAR_ZENOH_PASSWORD: ${WINDSAR_ZENOH_PASSWORD:-}
    networks: [windsar]
    depends_on:
      - zenoh-router
    healthcheck:
      test: ["CMD", "python", "-m", "wind_server", "health", "--timeout", "5"]
      interval: 10s
      timeout: 10s
      retries: 6
    restart: unless-stopped

  trainer:
    image: windsar:latest
    # the wind server is its own service: the trainer never starts one, and reaches it through the router
    # (trainer/envs.py applies WINDSAR_ZENOH_* on top of --wind-endpoint)
    command: ["python", "-m", "trainer.train", "--no-start-server"]
    environment:
      WINDSAR_ZENOH_MODE: client
      WINDSAR_ZENOH_CONNECT: tcp/zenoh-router:7447
      WINDSAR_ZENOH_SHM: "false"
      WINDSAR_ZENOH_USER: ${WINDSAR_ZENOH_USER:-}
      WINDSAR_ZENOH_PASSWORD: ${WINDSAR_ZENOH_PASSWORD:-}
    networks: [windsar]
    depends_on:
      wind-server:
        condition: service_healthy
    volumes:
      - ./runs:/app/runs
      - ./checkpoints:/app/checkpoints

networks:
  windsar: {}
