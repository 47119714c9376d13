#!/bin/bash
# The GPU measurements of issues 3 and 4, in priority order, for a device call whose time is scarce:
# every step writes its JSON and log under $OUT as it goes, so a call cut short keeps what finished.
#
#   bash benchmarks/gpu_suite.sh                      # all steps
#   STEPS="gen_cold gen_warm padding" bash benchmarks/gpu_suite.sh
#
# Needs OUT (a folder). gen_warm times the second process on the cache that gen_cold filled
# (MJXEVO_CACHE_DIR, or the user cache). Approximate wall times on an H100 are in brackets.
set -u
: "${OUT:?set OUT to the results folder}"
mkdir -p "$OUT"
STEPS=${STEPS:-"warp_step warp_profile gen_cold gen_warm padding reference warp_reference warp_sweep8 sweep8 sweep8_tight profile warp_evolution evolution warp_evolution_sweep warp_navigation_round"}
nvidia-smi --query-gpu=name,driver_version --format=csv > "$OUT/smi.txt" 2>&1
IMPLS=${IMPLS:-"jax warp"}  # MJX implementations of the gen_* and padding steps
TAG=${TAG:-}  # appended to every step's file names
GEN="benchmarks/bench_engine.py --physics fast --task rotation --runs 1 --once"
run() {
    local name=$1$TAG; shift
    echo "== $name $(date +%T)"
    python3 "$@" --out "$OUT/$name.json" > "$OUT/$name.log" 2>&1
    grep -v "^W[0-9]\{4\} \|Failed to import" "$OUT/$name.log" | tail -4
}
for s in $STEPS; do
    case $s in
        gen_cold) run gen_cold $GEN --impl $IMPLS --cpu-episodes 256 ;;  # one generation on both MJX impls, cold caches, + C MuJoCo [~150 s]
        gen_warm) run gen_warm $GEN --impl $IMPLS ;;  # the same in a new process: warm trace, XLA and Warp kernel caches [~60 s]
        padding) run padding benchmarks/bench_engine.py --no-engine --padding 2 --padding-batch 1024 --duration 2 --impl $IMPLS ;;  # [~100 s]
        reference) run reference benchmarks/bench_engine.py --physics reference --bodies 4 --duration 0.4 --once --cpu-episodes 32 --max-hinges 12 --slack 0.34 ;;  # JAX at the reference profile, ~70 ms a step: tiny (0.4 s has no rotation fitness: SPEC drops 2 samples) [H100: 166 s]
        warp_reference) run warp_reference benchmarks/bench_engine.py --physics reference --bodies 25 --duration 1 --once --cpu-episodes 64 --impl warp ;;  # one generation's bodies at the reference profile, 1-s episodes [~150 s?]
        sweep8) run sweep8 benchmarks/bench_engine.py --physics fast --runs 8 --duration 4 --once --cpu-episodes 256 ;;  # [~130 s]
        sweep8_tight) run sweep8_tight benchmarks/bench_engine.py --physics fast --runs 8 --duration 4 --once --max-hinges 12 --slack 0.34 --merge-below 4096 ;;  # [~150 s]
        profile) run profile benchmarks/profile_step.py --body 9 --templates 1 --max-hinges 12 --slack 0.34 --batch 4096 256 ;;  # [~60 s]
        warp_profile) MJXEVO_WARP_GRAPH_MODE=NONE run warp_profile benchmarks/profile_step.py --impl warp --body 9 --templates 1 --max-hinges 20 --slack 10 --batch 1024 8192 ;;  # where a Warp step of the paper run's 19-hinge, 96-geom template goes, kernels traced one by one [~120 s?]
        warp_step) run warp_step benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 12 --slack 0.34 --batches 256 4096 --duration 1 --impl jax warp ;;  # JAX vs MuJoCo Warp, tight template
        warp_graph) for g in JAX WARP_STAGED NONE; do MJXEVO_WARP_GRAPH_MODE=$g run warp_graph_$g benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 12 --slack 0.34 --batches 256 4096 --duration 1 --impl warp; done ;;  # Warp's CUDA-graph modes (default WARP)
        determinism) XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_deterministic_ops=true" run gen_det1 $GEN --impl jax --cpu-episodes 256
                     XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_deterministic_ops=true" run gen_det2 $GEN --impl jax
                     python3 benchmarks/compare_runs.py "$OUT"/gen_det1$TAG.json "$OUT"/gen_det2$TAG.json --impl jax --out "$OUT/determinism$TAG.json" ;;  # is MJX-JAX bitwise reproducible with XLA's deterministic ops, at what cost? [~200 s]
        warp_warm) WC=$(mktemp -d)  # Warp on a cold, then a warm cache of its own (warm failed in graph capture before the
                   MJXEVO_CACHE_DIR=$WC run warp_cold $GEN --impl warp --cpu-episodes 256  # stream-count workaround,
                   MJXEVO_CACHE_DIR=$WC run warp_warm $GEN --impl warp                     # engine.count_external_streams); same results twice?
                   python3 benchmarks/compare_runs.py "$OUT"/warp_cold$TAG.json "$OUT"/warp_warm$TAG.json --impl warp --out "$OUT/determinism_warp$TAG.json" ;;
        warp_sweep8) run warp_sweep8 benchmarks/bench_engine.py --physics fast --runs 8 --duration 4 --once --impl warp ;;
        warp_sweep80) run warp_sweep80 benchmarks/bench_engine.py --physics fast --runs 80 --duration 4 --impl warp --cpu-episodes 256 ;;  # issue 3's sweep-sized workload, 2 calls (the second: steady state) [~250 s]
        sweep80) run sweep80 benchmarks/bench_engine.py --physics fast --runs 80 --duration 4 --impl jax --cpu-episodes 256 ;;
        evolution) run evolution benchmarks/bench_evolution.py configs/paper/reference/rotation-sexual-lamarckian.yaml --generations 1 --engine mjx ;;  # [~6 min]
        warp_evolution) run warp_evolution benchmarks/bench_evolution.py configs/paper/reference/rotation-sexual-lamarckian.yaml --generations 1 --engine mjx-warp ;;
        warp_evolution2) run warp_evolution2 benchmarks/bench_evolution.py configs/paper/reference/rotation-sexual-lamarckian.yaml --generations 2 --engine mjx-warp ;;  # one paper run's estimate [H100: ~290 s warm, ~340 cold]
        warp_evolution_sweep) run warp_evolution_sweep benchmarks/bench_evolution.py configs/paper/reference/rotation-*.yaml --seeds 0-1 --generations 2 --engine mjx-warp ;;  # the 4 rotation conditions x 2 seeds in one process [~350 s?]
        warp_navigation_round) run warp_navigation_round benchmarks/bench_engine.py --physics fast --task navigation --runs 4 --duration 60 --once --impl warp --cpu-episodes 64 ;;  # one RevDE round of 4 navigation runs (60 s at 1 ms) [~200 s?]
        warp_calls) for k in ${CALLS:-1 10 50}; do MJXEVO_WARP_STEPS_PER_CALL=$k run warp_calls_$k benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 256 1024 8192 --duration 2 --impl warp; done ;;  # physics steps per MuJoCo Warp FFI call (warp_steps), the paper run's 19-hinge template [~40 s each, warm]
        warp_calls_nav) for k in ${CALLS_NAV:-1 200}; do MJXEVO_WARP_STEPS_PER_CALL=$k run warp_calls_nav_$k benchmarks/bench_step.py --task navigation --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 1024 8192 --duration 1 --impl warp; done ;;  # the same at fast_navigation (1 ms, 200 steps a tick)
        warp_calls_jaxgraph) MJXEVO_WARP_GRAPH_MODE=JAX XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer=FUSION,CUSTOM_CALL,WHILE,CONDITIONAL" run warp_calls_jaxgraph benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 256 1024 8192 --duration 2 --impl warp ;;  # Warp's steps captured in XLA's command buffers, loops included
        warp_navigation_sweep) run warp_navigation_sweep benchmarks/bench_engine.py --physics fast --task navigation --runs 8 --duration 60 --once --impl warp ;;  # one RevDE round of 8 navigation runs (a sweep's children, 6,000 episodes)
        *) echo "unknown step $s" >&2; exit 2 ;;
    esac
done
find "$OUT" -name "*.xplane.pb" -delete  # profiler raw data; the Perfetto trace and summary stay
echo "== end $(date +%T)"
