#!/bin/sh
# Stages the run folders under runs/ for a commit: every JSON file (job records, ch8 job files,
# setup fits, claims), the reports, and the optimiser state (*.optimizer.json) of the runs that
# are not complete. A complete ch6 job or ch8 run loads from its .run.json alone, so its
# optimiser state stays out of git (and leaves it once the run completes). The logs
# (runs.jsonl) and tables (*.csv) are left out: a rerun of the command loads every job and
# writes them again.
set -eu
cd "$(dirname "$0")"
git add .gitignore README.md stage.sh
find . -type f \( -name '*.json' -o -name '*.md' \) ! -name '*.optimizer.json' -exec git add {} +
find . -type f -name '*.optimizer.json' | while read -r state; do
    run="${state%.optimizer.json}.run.json"
    if ! grep -q '"complete":true' "$run" 2>/dev/null; then
        git add -f "$state"
    elif git ls-files --error-unmatch "$state" >/dev/null 2>&1; then
        git rm -q --cached "$state"
    fi
done
