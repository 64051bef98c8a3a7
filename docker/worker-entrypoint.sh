#!/bin/sh
# Join the Ray cluster at $RAY_HEAD (host:port) as a node with $RAY_NODE_CPUS CPUs (and
# $RAY_NODE_GPUS GPUs), then run the given command (`flowroute worker`) with RAY_ADDRESS=auto
# so its driver attaches to this node. Without RAY_HEAD the command runs as it is (the head,
# or a worker with its own local Ray).
set -eu
if [ -z "${RAY_HEAD:-}" ]; then
  exec "$@"
fi
ray start --address="$RAY_HEAD" --num-cpus="${RAY_NODE_CPUS:-2}" --num-gpus="${RAY_NODE_GPUS:-0}" --disable-usage-stats
export RAY_ADDRESS=auto
# Leave the cluster when the worker exits, so a scaled-down container does not linger as a node.
trap 'ray stop --force >/dev/null 2>&1 || true' EXIT
"$@" &
child=$!
# Pass SIGTERM on: the worker gives its running jobs back to the queue, then exits.
trap 'kill -TERM "$child" 2>/dev/null || true' TERM INT
status=0
wait "$child" || status=$?
if kill -0 "$child" 2>/dev/null; then
  status=0
  wait "$child" || status=$?
fi
exit "$status"
