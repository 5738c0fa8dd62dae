#!/usr/bin/env bash
# Produce the results files the documentation renders (docs/results/<name>/), each with the
# command that made it in command.txt beside it. Then `python scripts/docs_results.py` renders
# them into docs/results/generated/ and the README's headline table.
#
#   bash scripts/docs_produce.sh [reproduce] [crosscheck] [benchmark] [learning] [sb3] [robustness] [robust-tree]
#                                [relaxation] [horizon] [calibration] [bench]
#   (default: reproduce crosscheck)
#
# benchmark, learning, robustness, robust-tree, relaxation, horizon, calibration and bench are opt-in: they take long (the full benchmark
# about 45 min on 2 cores, the learners' 9 x 9 x 10 map against their twins about 2 h, the robust MPC's about 30 min,
# the memory learner's 7 x 7 x 10 QLV map about 2.5 h (its MPC's QLV plans compiled to C, shared by every cell), its horizon
# study on one cell about 40 min, the joint EKF's calibration three identify studies of 40 runs, a few minutes each;
# learning trains three policies, about 12 min, then scores them in the benchmark's store,
# so run it after benchmark), and bench's times mean something only on a quiet machine.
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
    learning)
      mkdir -p docs/results/learning
      : > docs/results/learning/command.txt
      specs=()
      for budget in 500 2000 8000; do
        cmd=(graspsim train --rollouts "$budget" --seed 0 --out "out/train-$budget" --benchmark none)
        "${cmd[@]}"
        echo "${cmd[*]}" >> docs/results/learning/command.txt
        cp "out/train-$budget/policy.json" "docs/results/learning/policy-$budget.json"
        cp "out/train-$budget/learning_curve.csv" "docs/results/learning/learning_curve-$budget.csv"
        specs+=(--controller "policy@path=docs/results/learning/policy-$budget.json")
      done
      cmd=(graspsim benchmark "${specs[@]}" --out out/benchmark)
      "${cmd[@]}"
      echo "${cmd[*]}" >> docs/results/learning/command.txt
      cp out/benchmark/scorecard.json docs/results/learning/scorecard.json
      cp out/train-8000/learning_curve.png docs/results/learning/learning_curve.png
      ;;
    robustness)
      cmd=(graspsim mismatch --alpha-scale 0.33:3:9 --beta-scale 0.33:3:9 --input-noise 5 --output-noise 5
           --seeds 10 --controllers "mpc-adaptive,mpc-adaptive@model=truth,fldb-adaptive,fldb-adaptive@model=truth"
           --max-runs 4000 --out out/robustness)
      "${cmd[@]}"
      mkdir -p docs/results/robustness
      cp out/robustness/results.json docs/results/robustness/
      echo "${cmd[*]}" > docs/results/robustness/command.txt
      ;;
    robust-tree)
      cmd=(graspsim mismatch --alpha-scale 0.33:3:9 --beta-scale 0.33:3:9 --input-noise 5 --output-noise 5
           --seeds 10 --controllers "mpc-robust,mpc-robust@model=truth,mpc" --seeds-per-task 10
           --max-runs 4000 --out out/robust-tree)
      "${cmd[@]}"
      mkdir -p docs/results/robust-tree
      cp out/robust-tree/results.json docs/results/robust-tree/
      echo "${cmd[*]}" > docs/results/robust-tree/command.txt
      ;;
    relaxation)
      cmd=(graspsim mismatch --tissue qlv --tau-scale 0.1:10:7 --relaxation 0:0.8:7 --input-noise 5 --output-noise 5
           --seeds 10 --controllers "mpc-adaptive@ekf.relaxation_basis=[0.1,1,10],mpc-adaptive@ekf.relaxation_basis=[0.1,1,10]@model=truth,mpc-adaptive"
           --codegen auto --max-runs 2000 --out out/relaxation)
      "${cmd[@]}"
      mkdir -p docs/results/relaxation
      cp out/relaxation/results.json docs/results/relaxation/
      echo "${cmd[*]}" > docs/results/relaxation/command.txt
      ;;
    horizon)
      # the memory learner and its twin at three horizons on a slow, strong relaxation
      L='mpc-adaptive@ekf.relaxation_basis=[0.1,1,10]'
      cmd=(graspsim mismatch --tissue qlv --tau-scale 2.15443469 --relaxation 0.8 --input-noise 5 --output-noise 5
           --seeds 5 --controllers "$L,$L@model=truth,$L@prediction_horizon=2,$L@prediction_horizon=2@model=truth,$L@prediction_horizon=4,$L@prediction_horizon=4@model=truth"
           --out out/horizon)
      "${cmd[@]}"
      mkdir -p docs/results/horizon
      cp out/horizon/results.json out/horizon/results.csv docs/results/horizon/
      echo "${cmd[*]}" > docs/results/horizon/command.txt
      ;;
    calibration)
      # the joint EKF's consistency at three random walks of ln alpha, ln beta (the default among them)
      mkdir -p docs/results/calibration
      : > docs/results/calibration/command.txt
      for walk in 0.001 0.003 0.01; do
        cmd=(graspsim identify --prior-draws --noise 1,5 --seeds 20 --set "ekf.walk_std=$walk,$walk,$walk"
             --out "out/calibration-$walk")
        "${cmd[@]}"
        cp "out/calibration-$walk/results.json" "docs/results/calibration/walk-$walk.json"
        echo "${cmd[*]}" >> docs/results/calibration/command.txt
      done
      ;;
    sb3)
      # needs stable-baselines3 and PyTorch (examples/sb3/train_sb3.py); the built-ins' runs are reused
      mkdir -p docs/results/learning
      c1=(python examples/sb3/train_sb3.py --timesteps 500000 --seed 0 --out out/sb3)
      c2=(graspsim benchmark --controller "policy@function=sb3_policy:act" --quick --out out/benchmark)
      "${c1[@]}"
      PYTHONPATH=examples/sb3 "${c2[@]}"
      cp out/benchmark/scorecard.json docs/results/learning/sb3_scorecard.json
      printf '%s\nPYTHONPATH=examples/sb3 %s\n' "${c1[*]}" "${c2[*]}" > docs/results/learning/sb3_command.txt
      ;;
    bench)
      cmd=(graspsim bench --out docs)
      "${cmd[@]}"
      echo "${cmd[*]}" > docs/bench.command.txt
      ;;
    *) echo "unknown target: $target (allowed: reproduce, crosscheck, benchmark, learning, sb3, robustness, robust-tree, relaxation, horizon, calibration, bench)" >&2; exit 2 ;;
  esac
done
