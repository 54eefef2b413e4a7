# Two ratslam-servers sharing one PostgreSQL (docs/scale-out.md): either answers for every
# map, and streams for a map the other writes are forwarded to it.
#   RATSLAM_DB_PASSWORD=... RATSLAM_CLUSTER_KEY=$(openssl rand -hex 32) \
#     docker compose -f docker/compose.postgres.yaml up -d
# (RATSLAM_CLUSTER_KEY: the servers' shared secret, at least 32 bytes; without it they
# do not start).
# (podman-compose: the same, and `down -t 20`). The servers publish on the host's loopback
# (RATSLAM_PORT, default 50051, and RATSLAM_PORT2, default 50052); PostgreSQL is reached
# only on the project's network. A separate file, not a profile of compose.yaml: Debian
# 12's podman-compose (1.0.3) ignores profiles and would start these services with it.
# The server image is docker/Dockerfile's (ratslam-server), the database image
# docker/postgres.Dockerfile's (ratslam-postgres); both are built when missing.
x-server: &server
  image: ratslam-server
  build:
    context: ..
    dockerfile: docker/Dockerfile
  depends_on:
    - postgres
  environment:
    PGPASSWORD: ${RATSLAM_DB_PASSWORD:-change-me}
    RATSLAM_CLUSTER_KEY: ${RATSLAM_CLUSTER_KEY}
  volumes:
    - ./server-postgres.pbtxt:/etc/ratslam/postgres.pbtxt:ro
  # A server that starts before PostgreSQL accepts connections exits; it is started again.
  restart: unless-stopped
  stop_grace_period: 20s   # longer than limits.drain_timeout_s
services:
  postgres:
    image: ratslam-postgres
    build:
      context: ..
      dockerfile: docker/postgres.Dockerfile
    environment:
      RATSLAM_DB_PASSWORD: ${RATSLAM_DB_PASSWORD:-change-me}
    volumes:
      - ratslam-postgres:/var/lib/postgresql/data
    restart: unless-stopped
  replica-1:
    <<: *server
    command: ["ratslam-server", "--config", "/etc/ratslam/postgres.pbtxt", "--advertise", "replica-1:50051"]
    ports:
      - "127.0.0.1:${RATSLAM_PORT:-50051}:50051"
  replica-2:
    <<: *server
    command: ["ratslam-server", "--config", "/etc/ratslam/postgres.pbtxt", "--advertise", "replica-2:50051"]
    ports:
      - "127.0.0.1:${RATSLAM_PORT2:-50052}:50051"
volumes:
  ratslam-postgres:
