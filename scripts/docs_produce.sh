#!/usr/bin/env bash
# Produce the results files the documentation renders (docs/results/<name>/), each with the
# command that made it in command.txt beside it. Then `python scripts/docs_results.py` renders
# them into docs/results/generated/ and the README's headline table.
#
#   bash scripts/docs_produce.sh [reproduce] [crosscheck] [benchmark] [bench]   (default: reproduce crosscheck)
#
# benchmark and bench are opt-in: they take long (the full benchmark about 45 min on 2 cores), and
# bench's times mean something only on a quiet machine.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL=${MUJOCO_GL:-disable}
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(reproduce crosscheck)
for target in "${targets[@]}"; do
  case "$target" in
    reproduce)
      cmd=(graspsim reproduce --out out/reproduce)
      "${cmd[@]}"
      mkdir -p docs/results/reproduce
      cp out/reproduce/results.json out/reproduce/table.txt docs/results/reproduce/
      cp out/reproduce/*.png docs/results/reproduce/
      echo "${cmd[*]}" > docs/results/reproduce/command.txt
      ;;
    crosscheck)
      cmd=(graspsim crosscheck --controllers feedforward,pid,fldb,olopt,mpc --json)
      mkdir -p docs/results/crosscheck
      "${cmd[@]}" > docs/results/crosscheck/results.json
      echo "${cmd[*]}" > docs/results/crosscheck/command.txt
      ;;
    benchmark)
      cmd=(graspsim benchmark --out out/benchmark)
      "${cmd[@]}"
      mkdir -p docs/results/benchmark
      cp out/benchmark/scorecard.json out/benchmark/scorecard.png docs/results/benchmark/
      echo "${cmd[*]}" > docs/results/benchmark/command.txt
      ;;
    bench)
      cmd=(graspsim bench --out docs)
      "${cmd[@]}"
      echo "${cmd[*]}" > docs/bench.command.txt
      ;;
    *) echo "unknown target: $target (allowed: reproduce, crosscheck, benchmark, bench)" >&2; exit 2 ;;
  esac
done
