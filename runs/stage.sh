#!/bin/sh
# Stages the run folders under runs/ for a commit: every JSON file (job records, ch8 job files,
# setup fits), the logs, tables and reports, and the optimiser state (*.optimizer.json) of the
# runs that are not complete. A complete ch6 job or ch8 run loads from its .run.json alone, so
# its optimiser state, which holds every observation, stays out of git.
set -eu
cd "$(dirname "$0")"
git add .gitignore README.md stage.sh
find . -type f \( -name '*.json' -o -name '*.jsonl' -o -name '*.csv' -o -name '*.md' \) \
    ! -name '*.optimizer.json' -exec git add {} +
find . -type f -name '*.optimizer.json' | while read -r state; do
    run="${state%.optimizer.json}.run.json"
    if ! grep -q '"complete":true' "$run" 2>/dev/null; then
        git add "$state"
    fi
done
