#!/bin/sh
# The image's entrypoint, a small dispatcher: with no arguments, or only options, it runs
# the server on the image's config (/etc/ratslam/server.pbtxt; options such as --db go to
# the server); a first argument that is not an option is a command of its own, so the
# image's other programs need no --entrypoint:
#   docker run --rm ratslam-server                    # the server
#   docker run --rm --network host ratslam-server ratslam-client --server 127.0.0.1:50051 health
#   docker run --rm -v ratslam-maps:/data ratslam-server ratslam-map --db /data/maps.db list
# The server replaces this shell (exec), so SIGTERM reaches it directly.
set -eu
# A cluster key given in the environment (docker/compose.postgres.yaml) becomes the private
# file the server's cluster_key_file names, and leaves the environment of what runs next.
if [ -n "${RATSLAM_CLUSTER_KEY:-}" ]; then
  (umask 077 && printf '%s\n' "$RATSLAM_CLUSTER_KEY" > /tmp/ratslam-cluster.key)
fi
unset RATSLAM_CLUSTER_KEY
case "${1:-}" in
  "" | -*) exec ratslam-server --config /etc/ratslam/server.pbtxt "$@" ;;
  *) exec "$@" ;;
esac
