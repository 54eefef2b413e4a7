# The RatSLAM map server.
#   docker build -f docker/Dockerfile -t ratslam-server .
#   docker run -d --name ratslam -p 127.0.0.1:50051:50051 -v ratslam-maps:/data ratslam-server
# The port is published on the host's loopback only: the server's config
# (docker/server.pbtxt, /etc/ratslam/server.pbtxt) has no access token. Mount a token file
# and a certificate, and that file with access_token_file and tls set, before publishing
# it on other interfaces. The entrypoint runs the server, or the image's other programs
# when they are named (docker/entrypoint.sh):
#   docker run --rm --network container:ratslam ratslam-server ratslam-client stats campus
# scripts/docker-test.sh builds and runs it with podman (`--format docker`: the OCI format
# drops HEALTHCHECK). The build stage installs scripts/debian-packages.txt, the list
# .ci/run installs; the runtime stage only scripts/debian-packages-runtime.txt, the
# libraries the programs load (tests check both).

FROM debian:12 AS build
WORKDIR /src
COPY scripts/install-deps.sh scripts/debian-packages.txt scripts/
RUN ./scripts/install-deps.sh && apt-get clean && rm -rf /var/lib/apt/lists/*
# Only what the three programs are built from, so that an edit elsewhere (docs, tests,
# scripts) rebuilds nothing.
COPY CMakeLists.txt ./
COPY cmake/ cmake/
COPY common/ common/
COPY proto/ proto/
COPY core/ core/
COPY storage/ storage/
COPY server/ server/
COPY client/ client/
COPY dataset/ dataset/
COPY sim/ sim/
COPY cli/ cli/
COPY eval/ eval/
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRATSLAM_BUILD_TESTS=OFF -DRATSLAM_BUILD_BENCHMARKS=OFF \
    && cmake --build build --target ratslam-server ratslam-client ratslam-map

FROM debian:12
COPY scripts/install-deps.sh scripts/debian-packages-runtime.txt /tmp/deps/
RUN /tmp/deps/install-deps.sh debian-packages-runtime.txt && apt-get clean && rm -rf /var/lib/apt/lists/* /tmp/deps
# A fixed uid and gid (10001), outside the system range, for the files on the volume.
RUN groupadd --gid 10001 ratslam \
    && useradd --uid 10001 --gid ratslam --no-create-home --no-log-init --home-dir /data --shell /usr/sbin/nologin ratslam \
    && mkdir -p /data && chown ratslam:ratslam /data
COPY --from=build /src/build/server/ratslam-server /src/build/client/ratslam-client /src/build/storage/ratslam-map \
     /usr/local/bin/
COPY docker/entrypoint.sh /usr/local/bin/ratslam-entrypoint
COPY docker/server.pbtxt /etc/ratslam/server.pbtxt
USER ratslam
VOLUME /data
EXPOSE 50051
# The health service, at the address and with the TLS of the config the server runs on.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
  CMD ["ratslam-client", "health", "--server-config", "/etc/ratslam/server.pbtxt"]
# SIGTERM (docker stop) drains open streams and commits every map before exiting.
STOPSIGNAL SIGTERM
ENTRYPOINT ["ratslam-entrypoint"]
