#!/usr/bin/env bash
# Replaces the demo passwords of deploy/zenoh/ with fresh random ones (the same password is
# written to the router's dictionary and to the client file that logs in with it).
#   deploy/make-credentials.sh              # in place, in deploy/zenoh/
#   deploy/make-credentials.sh OUT_DIR      # a copy with new passwords in OUT_DIR
# Copy the result to each machine: robot-users.txt and robot-services.json5 to the robot,
# base-station-*.{txt,json5} and the base station's router file to the base station, and
# operator.json5 to each operator. Keep them out of version control once they are real.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/zenoh}"
if [[ "$out" != "$here/zenoh" ]]; then
    mkdir -p "$out"
    cp "$here"/zenoh/*.json5 "$here"/zenoh/*.txt "$out"/
fi
for user in robot-services base-station base-station-services operator; do
    password="$(head -c 24 /dev/urandom | base64 | tr -d '/+=' | head -c 32)"
    old="demo-${user}-change-me"
    # The current password of this user, whatever it is, from the dictionary that holds it.
    for dict in "$out"/robot-users.txt "$out"/base-station-users.txt; do
        current="$(grep "^${user}:" "$dict" | cut -d: -f2- || true)"
        [[ -n "$current" ]] && old="$current"
    done
    sed -i "s|^${user}:.*|${user}:${password}|" "$out"/robot-users.txt "$out"/base-station-users.txt
    sed -i "s|\"${old}\"|\"${password}\"|g" "$out"/*.json5
done
chmod 600 "$out"/*.txt "$out"/*.json5
echo "new passwords written to $out"
