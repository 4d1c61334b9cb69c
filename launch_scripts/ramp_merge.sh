#!/usr/bin/env bash
# The three-vehicle ramp merge over ROS 2: launch.sh scenarios/ramp_merge.toml [options].
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
exec "$here/launch.sh" "$here/../scenarios/ramp_merge.toml" "$@"
