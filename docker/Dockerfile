# A Debian 12 image that builds the project and runs the README's main command.
#   docker build -f docker/Dockerfile -t ratslam .
#   docker run --rm ratslam
FROM debian:12
WORKDIR /src
COPY scripts/ scripts/
RUN ./scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN ./scripts/build.sh --target ratslam-eval
CMD ["./build/eval/ratslam-eval", "run", "--config", "config/sim_loop.pbtxt"]
