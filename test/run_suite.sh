#!/usr/bin/env bash
# `make test`: the tests that fly no mission on WORKERS pytest-xdist workers at once, then the
# end-to-end missions (marker e2e) one at a time, since each mission takes both cores of the
# 2-core machines the suite runs on. Exit 0 only when both phases passed.
# Usage: test/run_suite.sh WORKERS [pytest args...]   (WORKERS 0: phase 1 without xdist)
set -u
workers=$1
shift
python -m pytest -n "$workers" -m "not e2e" "$@"
a=$?
python -m pytest -m e2e "$@"
b=$?
say() { echo "make test: $*"; }
name() {  # pytest's exit codes
    case $1 in 0) echo passed ;; 1) echo 'tests FAILED' ;; 5) echo 'no test selected' ;;
        *) echo "pytest error $1" ;; esac
}
say "phase 1 (no mission, $workers workers): $(name $a); phase 2 (missions, one at a time): $(name $b)"
# 5 (nothing selected) is fine for one phase: pytest args that select the other phase's tests
if [[ $a == 5 && $b == 5 ]]; then exit 5; fi
for rc in $a $b; do
    if [[ $rc != 0 && $rc != 5 ]]; then exit "$rc"; fi
done
exit 0
