#!/usr/bin/env bash
# Clone this repository into a temporary folder, make a fresh virtual environment there and run
# the two commands of the README's Quick start block, exactly as written. Exit status: theirs.
set -euo pipefail
repo=$(git -C "$(dirname "$0")/.." rev-parse --show-toplevel)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
git clone --quiet "$repo" "$work/vjsim"
cd "$work/vjsim"
commands=$(awk '/^## [Qq]uick start/{f=1;next} f&&/^```/{if(inblk){exit}inblk=1;next} f&&inblk{print}' README.md)
[ "$(printf '%s\n' "$commands" | grep -c .)" = 2 ] || { echo "README Quick start must hold exactly two commands" >&2; exit 2; }
printf '%s\n' "$commands" | sed 's/^/+ /'
bash -euo pipefail -c "$commands"
