# The RatSLAM map server.
#   docker build -f docker/Dockerfile -t ratslam-server .
#   docker run --rm -p 50051:50051 -v ratslam-maps:/data ratslam-server
# Both stages install exactly scripts/debian-packages.txt, the list .ci/run installs (a
# test checks that they stay the same).

FROM debian:12 AS build
WORKDIR /src
COPY scripts/ scripts/
RUN ./scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRATSLAM_BUILD_TESTS=OFF -DRATSLAM_BUILD_BENCH=OFF \
    && cmake --build build --target ratslam-server ratslam-client ratslam-map

FROM debian:12
COPY scripts/ /opt/ratslam/scripts/
RUN /opt/ratslam/scripts/install-deps.sh && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/build/server/ratslam-server /src/build/client/ratslam-client /src/build/storage/ratslam-map \
     /usr/local/bin/
COPY docker/server.pbtxt /etc/ratslam/server.pbtxt
RUN useradd --system --uid 10001 --home-dir /data ratslam && mkdir -p /data && chown ratslam /data
USER ratslam
VOLUME /data
EXPOSE 50051
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s \
  CMD ["ratslam-client", "--server", "127.0.0.1:50051", "health"]
# SIGTERM (docker stop) drains open streams and commits every map before exiting.
STOPSIGNAL SIGTERM
ENTRYPOINT ["ratslam-server", "--config", "/etc/ratslam/server.pbtxt"]
