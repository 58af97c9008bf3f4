#!/usr/bin/env bash
# Why the paper's setup learns nothing (issue 39, part 2): SAC under
# `experiment paper --setup paper`'s cell definition (the standard budget:
# 1 000 episodes, 64-64, uniform warm-up, the paper's observation and the
# running-ratio reward of Eq. 18), with one thing changed at a time, 3 seeds
# each. Each run is measured as a grid cell is: `policy.bin` through the
# kernel on the 100 evaluation episodes from seed 0.
#
#   docs/results/paper-diagnosis/run.sh BIN OUT [CHANGE ...]
#
# BIN: the `aerocharge` binary (target/release/aerocharge); OUT: where the
# run directories go (OUT/<change>-s<seed>, each with evaluate.json); the
# changes default to all of them, one at a time (`ego+slot-ratio` makes two
# at once); EPISODES=N trains N episodes instead of the
# cell's 1 000. A finished run (evaluate.json there) is skipped; a run with a
# checkpoint resumes.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
bin="$1"
out="$2"
shift 2
changes=("$@")
episodes="${EPISODES:-1000}"
if [ "${#changes[@]}" -eq 0 ]; then
    changes=(ego slot-ratio tour-warmup reward-x10 lr-batch entropy-0)
fi
mkdir -p "$out"
for change in "${changes[@]}"; do
    # the scenario: the paper's (the defaults) unless the change is in it
    scenario="$out/$change-scenario.toml"
    : >"$scenario"
    train="$out/$change-train.toml"
    cp "$here/paper-train.toml" "$train"
    # a change is one of the names below, or several joined by `+`
    for part in ${change//+/ }; do
        case "$part" in
            paper) ;;
            ego) echo 'observation = "ego"' >>"$scenario" ;;
            slot-ratio) echo 'reward = "slot-ratio"' >>"$scenario" ;;
            tour-warmup)
                # the recipe's warm-up: 20 000 steps of the tour, 30 % uniform
                sed -i -e 's/^warmup = .*/warmup = "tour"/' \
                    -e 's/^learning_starts = .*/learning_starts = 20000/' "$train" ;;
            reward-x10) sed -i 's/^reward_scale = .*/reward_scale = 10.0/' "$train" ;;
            lr-batch)
                sed -i -e 's/^batch = .*/batch = 64/' -e 's/^lr = .*/lr = 0.001/' "$train" ;;
            entropy-0) echo 'target_entropy = 0.0' >>"$train" ;;
            *) echo "run.sh: unknown change '$part'" >&2; exit 2 ;;
        esac
    done
    for seed in 0 1 2; do
        dir="$out/$change-s$seed"
        if [ -f "$dir/evaluate.json" ]; then
            continue
        fi
        if [ -f "$dir/checkpoint.bin" ]; then
            "$bin" train --resume "$dir" --episodes "$episodes" --final-episodes 1 >>"$dir.log" 2>&1
        else
            rm -rf "$dir"
            "$bin" train --config "$train" --scenario "$scenario" --seed "$seed" \
                --episodes "$episodes" --final-episodes 1 --out "$dir" >"$dir.log" 2>&1
        fi
        "$bin" evaluate --policy "$dir/policy.bin" --scenario "$scenario" \
            --episodes 100 --out "$dir/evaluate.json" >"$dir/evaluate.txt"
        echo "$change seed $seed: $(grep -m1 policy.bin "$dir/evaluate.txt" || true)"
    done
done
