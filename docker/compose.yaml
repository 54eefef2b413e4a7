# docker compose -f docker/compose.yaml up -d      (podman-compose: the same, and `down -t 20`)
# Uses the image ratslam-server when it is there (docker build ... -t ratslam-server, or
# scripts/docker-test.sh), and builds it otherwise; `up --build` rebuilds it. The port is
# published on the host's loopback only (RATSLAM_PORT, default 50051).
services:
  ratslam-server:
    image: ratslam-server
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:${RATSLAM_PORT:-50051}:50051"
    volumes:
      - ratslam-maps:/data
    restart: unless-stopped
    stop_grace_period: 20s   # longer than limits.drain_timeout_s (podman-compose ignores it: down -t 20)
volumes:
  ratslam-maps:
