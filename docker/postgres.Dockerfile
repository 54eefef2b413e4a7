# PostgreSQL 15 from Debian, for the maps of docker/compose.postgres.yaml: built from the
# same Debian 12 as the server's image, so that it builds where no registry is reachable
# (scripts/docker-test.sh). Any PostgreSQL 12 or newer serves as well, such as the
# official postgres:15 image or a managed database.
#   docker build -f docker/postgres.Dockerfile -t ratslam-postgres .
# On its first start it makes a cluster on the volume with the role ratslam, whose
# password is RATSLAM_DB_PASSWORD (required), and the database maps.

FROM debian:12
COPY scripts/install-deps.sh scripts/debian-packages-postgres.txt /tmp/deps/
RUN /tmp/deps/install-deps.sh debian-packages-postgres.txt && apt-get clean && rm -rf /var/lib/apt/lists/* /tmp/deps \
    && mkdir -p /var/lib/postgresql/data && chown postgres:postgres /var/lib/postgresql/data \
    && chmod 700 /var/lib/postgresql/data
COPY docker/postgres-entrypoint.sh /usr/local/bin/ratslam-postgres-entrypoint
USER postgres
ENV PGDATA=/var/lib/postgresql/data
VOLUME /var/lib/postgresql/data
EXPOSE 5432
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=3 \
  CMD ["/usr/lib/postgresql/15/bin/pg_isready", "-h", "127.0.0.1", "-U", "ratslam", "-d", "maps"]
# SIGINT: PostgreSQL's fast shutdown (SIGTERM would wait for every client to leave).
STOPSIGNAL SIGINT
ENTRYPOINT ["ratslam-postgres-entrypoint"]
