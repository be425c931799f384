#!/usr/bin/env bash
# Mutation runs of the training side's core (issue 17): one mutmut 2 session per target, each mutating only the
# named functions and running only the fast tests of that behaviour. Each target works in its own copy of the
# repository under WORK, so the checkout is never touched; a finished target (results.txt) is skipped, and an
# interrupted one continues from mutmut's cache.
#
#   tools/mutation/run.sh [WORK [TARGET...]]      WORK defaults to /tmp/gamma-mutation; targets: all four
#
# mutmut 2.5.1 lives in its own venv (WORK/venv; its pins clash with ours). Survivors are then judged by hand:
# `cd WORK/TARGET && WORK/venv/bin/mutmut show ID`.
set -u
REPO=$(cd "$(dirname "$0")/../.." && pwd)
WORK=${1:-/tmp/gamma-mutation}; shift || true
PY=$REPO/.venv/bin/python
export JAX_PLATFORMS=cpu JAX_COMPILATION_CACHE_DIR=$WORK/xla XLA_FLAGS=--xla_backend_optimization_level=0
mkdir -p "$WORK"
[ -x "$WORK/venv/bin/mutmut" ] || { python3 -m venv "$WORK/venv" && "$WORK/venv/bin/pip" install -q "mutmut[patch]==2.5.1"; }

run_target() {  # name file functions tests...
    local name=$1 file=$2 funcs=$3; shift 3
    local dir=$WORK/$name
    if [ -f "$dir/results.txt" ]; then echo "== $name: done before (see $dir/results.txt)"; return; fi
    if [ ! -f "$dir/.mutmut-cache" ]; then
        rm -rf "$dir"; mkdir -p "$dir"
        cp -r "$REPO/src" "$REPO/tests" "$REPO/pyproject.toml" "$dir"/
        find "$dir" -name __pycache__ -type d -exec rm -rf {} +
        (cd "$dir" && $PY "$REPO/tools/mutation/patch_for.py" "$file" "$funcs" > target.patch)
    fi
    cd "$dir"
    local runner="env PYTHONPATH=$dir/src XLA_FLAGS=$XLA_FLAGS $PY -m pytest -x -q -p no:cacheprovider -m 'not slow' $*"
    echo "== $name: $(date)  runner: $runner"
    "$WORK/venv/bin/mutmut" run --paths-to-mutate "$file" --use-patch-file target.patch --runner "$runner" \
        --tests-dir tests --simple-output --no-progress
    # mutmut's exit status is a bit mask (2 survived, 4 timed out, 8 suspicious); bit 1 is its own failure
    if (( $? & 1 )); then echo "== $name: mutmut failed; rerun to continue from its cache"; return; fi
    "$WORK/venv/bin/mutmut" results > results.txt 2>&1
    echo "== $name done: $(date)"
}

targets=${*:-stats unstuck selection ppo}
for t in $targets; do
    case $t in
    stats) run_target stats src/gamma_coop/evaluation/stats.py '*' tests/test_stats_report.py \
        tests/test_grid.py::test_across_layouts_counts_where_each_hypothesis_holds ;;
    unstuck) run_target unstuck src/gamma_coop/partners/base.py policy_partner,own_pose tests/test_unstuck.py \
        "tests/test_generative.py::test_unstuck_rule_rules_out_the_actions_that_did_not_move" ;;
    selection) run_target selection src/gamma_coop/generative/vae.py select_epochs,beta \
        tests/test_selection.py::test_the_kl_schedule_steers_validation_kl_into_its_band_and_back \
        tests/test_generative.py::test_kl_target_selection_by_hand \
        tests/test_selection.py::test_the_served_model_is_the_epoch_the_selection_chose ;;
    ppo) run_target ppo src/gamma_coop/rl/ppo.py \
        ppo_loss,gae,_normalise_per_kind,_value_moments,_update_value_stats,_normalise,explained_variance,shaping_weight \
        tests/test_ppo.py::test_gae_matches_a_hand_computation tests/test_ppo.py::test_explained_variance_against_numpy \
        tests/test_ppo_loss.py tests/test_ppo.py::test_shaping_weight_anneals_to_zero ;;
    *) echo "unknown target $t (stats, unstuck, selection, ppo)"; exit 2 ;;
    esac
done
