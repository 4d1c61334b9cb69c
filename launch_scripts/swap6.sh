#!/usr/bin/env bash
# The six-agent position swap over ROS 2: launch.sh scenarios/swap6.toml [options].
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
exec "$here/launch.sh" "$here/../scenarios/swap6.toml" "$@"
