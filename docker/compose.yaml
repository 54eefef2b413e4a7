# docker compose -f docker/compose.yaml up -d
services:
  ratslam-server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:50051:50051"
    volumes:
      - ratslam-maps:/data
    restart: unless-stopped
    stop_grace_period: 20s   # longer than limits.drain_timeout_s
volumes:
  ratslam-maps:
