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
        warp_profile_nav) MJXEVO_WARP_GRAPH_MODE=NONE run warp_profile_nav benchmarks/profile_step.py --impl warp --task navigation --duration 0.1 --body 9 --templates 1 --max-hinges 20 --slack 10 --batch 8192 ;;  # the same at fast_navigation (0.5 ms since session 21) and the batch a sweep round fills: where the study's compute goes [~150 s cold?]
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
        warp_evolution_sweep) run warp_evolution_sweep benchmarks/bench_evolution.py configs/paper/reference/rotation-*.yaml --seeds 0-1 --generations 2 --engine mjx-warp ${DEADLINE:+--deadline-s $DEADLINE} ;;  # the 4 rotation conditions x 2 seeds in one process: the 16-run sweep's rotation learning group, generations 0 and 1 [~350 s?]
        warp_navigation_round) run warp_navigation_round benchmarks/bench_engine.py --physics fast --task navigation --runs 4 --duration 60 --once --impl warp --cpu-episodes 64 ;;  # one RevDE round of 4 navigation runs (60 s at fast_navigation) [~200 s?]
        warp_calls) for k in ${CALLS:-1 10 50}; do MJXEVO_WARP_STEPS_PER_CALL=$k run warp_calls_$k benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 256 1024 8192 --duration 2 --impl warp; done ;;  # physics steps per MuJoCo Warp FFI call (warp_steps), the paper run's 19-hinge template [~40 s each, warm]
        warp_calls_nav) for k in ${CALLS_NAV:-1 200}; do MJXEVO_WARP_STEPS_PER_CALL=$k run warp_calls_nav_$k benchmarks/bench_step.py --task navigation --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 1024 8192 --duration 1 --impl warp; done ;;  # the same at fast_navigation (0.5 ms since session 21: 400 steps a tick)
        warp_calls_jaxgraph) MJXEVO_WARP_GRAPH_MODE=JAX XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer=FUSION,CUSTOM_CALL,WHILE,CONDITIONAL" run warp_calls_jaxgraph benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 256 1024 8192 --duration 2 --impl warp ;;  # Warp's steps captured in XLA's command buffers, loops included
        warp_nav_run_round) run warp_nav_run_round benchmarks/bench_engine.py --physics fast --task navigation --runs 1 --duration 60 --once --impl warp ;;  # one RevDE round of one paper navigation run (25 bodies x 30, 60 s at 0.5 ms: 120,000 steps): a run's wall is about its rounds' sum [~200 s cold?]
        warp_navigation_sweep) run warp_navigation_sweep benchmarks/bench_engine.py --physics fast --task navigation --runs ${NAV_RUNS:-8} --duration 60 --once --impl warp ;;  # one RevDE round of 8 navigation runs (a sweep's children, 6,000 episodes of 60 s) [session 28, H200: 463.6 s, 115.7 s of it compile; 344.0 s of run: the 12-hinge group about 80 s, the 19-hinge chunk 154.5 s, the 20-hinge group 108.9 s, one after another; read with the one-line shift of the verbose lines of Warp runs before session 29]
        warp_probe) B="benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 1024 --impl warp"
                    for k in 1 10; do MJXEVO_WARP_STEPS_PER_CALL=$k run warp_probe_$k $B --duration 2; done  # graph captures per call
                    MJXEVO_WARP_GRAPH_CONDITIONAL=0 run warp_probe_nocond $B --duration 2  # fixed solver iterations
                    MJXEVO_WARP_GRAPH_CONDITIONAL=0 MJXEVO_WARP_GRAPH_MODE=JAX XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer=FUSION,CUSTOM_CALL,WHILE,CONDITIONAL" run warp_probe_jaxgraph $B --duration 2  # the whole rollout one XLA command buffer
                    run warp_probe_long $B --duration 30 ;;  # a paper-length episode
        warp_round) run warp_round benchmarks/bench_engine.py --physics fast --runs 1 --duration 30 --once --impl warp ;;  # one RevDE round of one paper run (25 bodies x 30, 30 s)
        warp_round_split) run warp_round_split benchmarks/bench_engine.py --physics fast --runs 1 --duration 30 --impl warp --no-engine --per-template ;;  # where that round's time goes: each template group alone, small ones also on C MuJoCo
        warp_sweep_round_rotation) run warp_sweep_round_rotation benchmarks/bench_engine.py --physics fast --task rotation --runs 8 --duration 30 --once --impl warp ;;  # and of its 8 rotation runs
        warp_evolution_sweep_gen0) run warp_evolution_sweep_gen0 benchmarks/bench_evolution.py configs/paper/reference/rotation-*.yaml --seeds 0 --generations 1 --engine mjx-warp ;;  # generation 0 of the 4 rotation conditions in one process
        warp_sweep16_nav) run warp_sweep16_nav benchmarks/bench_evolution.py configs/paper/reference/navigation-*.yaml configs/paper/reference/rotation-*.yaml --seeds 0-1 --generations 1 --engine mjx-warp ${DEADLINE:+--deadline-s $DEADLINE} ;;  # the 8 conditions x 2 seeds in one process, generation 0, navigation's learning group first: its rounds as they end (a navigation round of 60,000 steps takes minutes) [> 600 s]
        warp_sweep16_rot) run warp_sweep16_rot benchmarks/bench_evolution.py configs/paper/reference/rotation-*.yaml configs/paper/reference/navigation-*.yaml --seeds 0-1 --generations 1 --engine mjx-warp --deadline-s ${DEADLINE:-420} ;;  # the same sweep, rotation's group first; no round starts after 420 s, but a navigation round 0 started before it runs on (~200 s) [450-600 s]
        warp_scaling) run warp_scaling benchmarks/bench_step.py --task navigation --body 9 --templates 1 --max-hinges 20 --slack 10 --batches ${SCALING_BATCHES:-16384 8192} --duration 0.4 --impl warp ;;  # does a chunk larger than 8,192 episodes step faster per episode? the paper run's 19-hinge template at fast_navigation (chunk_scaling_navigation_warp_h100.json ran this by hand) [~70 s on a warm Warp cache]
        warp_tick_runs) for t in 0 1; do MJXEVO_WARP_TICK_RUNS=$t run warp_tick_runs_$t benchmarks/bench_step.py --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 768 --duration 30 --impl warp; done ;;  # a paper rotation episode (its ticks: 49-51 steps) as one scan stepping 51 a tick and discarding the extra, then as rollout.tick_runs' runs of equal ticks (the default) [~60 s]
        warp_tick_runs_nav) for t in 0 1; do MJXEVO_WARP_TICK_RUNS=$t run warp_tick_runs_nav_$t benchmarks/bench_step.py --task navigation --body 9 --templates 1 --max-hinges 20 --slack 10 --batches 768 8192 --duration 4 --impl warp; done ;;  # the same at fast_navigation (0.5 ms since session 21: ticks of about 400 steps), a run's and a sweep round's chunk [~80 s]
        warp_step_bodies_nav) for b in 0 9 15; do run warp_step_bodies_nav_$b benchmarks/bench_step.py --task navigation --body $b --templates 1 --max-hinges 20 --slack 10 --batches 768 --duration 4 --impl warp; done ;;  # one body of 1, 3 and 9 hinges replicated in the 19-hinge template at fast_navigation: session 25's body 9 (3 hinges) stepped at 0.50 ms, a round of 24 diverse bodies (1-9 hinges) at 0.79 ms; is the gap the bodies' size or their diversity? (session 27: 564, 507 and 780 µs: the 9-hinge body alone steps as slowly as the round; size, not diversity) [~40 s each, warm]
        warp_iters_nav) i=0; for ph in ${ITERS_PHYSICS:-fast implicit05ms_floor_it10_mcp64 fast}; do i=$((i+1)); run warp_iters_nav_${i}_$ph benchmarks/bench_engine.py --physics $ph --task navigation --runs 1 --duration 4 --impl warp; done ;;  # one navigation round's bodies (25 x 30, 4-s episodes) at fast_navigation (Newton cap 4), then at a cap of 10 (session 23's fidelity candidate): its cost on a GPU, where the solver loop runs until a batch's slowest episode converges (benchmarks/solver_iterations.py estimates +7 % graph nodes at 768 episodes). Warm second calls, cap 4 timed before and after: session 25's one-call version ran cap 4 first on a fresh machine and could not resolve it (session 27: 6.40, 6.68 and 6.43 s of run, +3.9 to +4.4 %) [~5 min cold]
        warp_iters_nav24) i=0; for ph in ${ITERS_PHYSICS:-fast implicit05ms_floor_it10_mcp64 fast}; do i=$((i+1)); run warp_iters_nav24_${i}_$ph benchmarks/bench_engine.py --physics $ph --task navigation --runs ${NAV_RUNS:-24} --duration 4 --impl warp; done ;;  # the same on a study-sized round (24 runs: 18,000 episodes of 4 s, chunks of up to 16,384), where the solver loop waits for the slowest of far more episodes (estimated +12 to +16 %) [session 28, H200: 41.90, 44.62, 41.92 s of run, warm; ~420 s]
        warp_evolution_nav0) run warp_evolution_nav0 benchmarks/bench_evolution.py configs/paper/reference/navigation-sexual-lamarckian.yaml --generations 1 --engine mjx-warp --deadline-s ${DEADLINE:-520} ;;  # generation 0 of one paper navigation run (50 robots) in the evolution loop, cut at the deadline with an estimate of the whole generation [session 28, H200: rounds of 100.2-100.5 s, estimated 1,038 s; ~560 s]
        cpg_cost) run cpg_cost benchmarks/cpg_cost.py --batches 768 8192 16384 ;;  # the CPG map in float64's range (rollout.cpg_advance) vs a plain float32 dot, per tick, and each one's distance from float64 (TF32?) [~60 s]
        warp_buckets16k) run warp_buckets16k benchmarks/bench_engine.py --physics fast --task navigation --runs ${NAV_RUNS:-24} --duration 4 --impl warp --bucket-sets warp8k warp warp8k ;;  # a study-sized navigation round (24 runs: 18,000 diverse episodes), 4-s episodes: chunks of at most 8,192 (the old default) vs 16,384 (the default since session 27), then 8,192 again; warm second calls (session 27: 47.1 vs 42.2 s, the third set cut by a 400-s limit) [> 400 s cold]
        warp_two_procs) (export XLA_PYTHON_CLIENT_MEM_FRACTION=${PAIR_MEM_FRACTION:-0.35}  # JAX takes 75 % of the card per process by default: two would not fit
                        PAIR="benchmarks/bench_step.py --task navigation --body ${PAIR_BODY:-15} --templates 1 --max-hinges 20 --slack 10 --batches ${PAIR_BATCH:-768} --duration 4 --impl warp"
                        run warp_solo $PAIR  # alone first: compiles the kernels and programs both processes then load from the caches
                        at=$(( $(date +%s) + ${PAIR_DELAY:-90} ))
                        run warp_pair_a $PAIR --start-at $at & run warp_pair_b $PAIR --start-at $at & wait) ;;  # do two latency-bound chains overlap on one GPU from two processes? the 9-hinge body (workload body 15) in the 19-hinge template, 768 episodes of 4 s (session 27: 0.78 ms a step alone, step_bodies_navigation_9hinge_warp_h200.json); each pair row has its start and end times and how long it waited for the common start [not run; ~200 s?]
        warp_share_nav40) run warp_share_nav40 benchmarks/bench_engine.py --physics fast --task navigation --runs ${NAV_RUNS:-40} --duration 4 --impl warp --cpu-group-share ${SHARES:-0.1 0 0.1} ;;  # the 80-run study's navigation round (30,000 episodes) with the offload budget at a tenth of the call (3,000: the 20-hinge group of 2,010 goes to C MuJoCo, host_cost.py: about 35 s on 15 workers at 4 s) and at 1,536 alone (only the 360 episodes of the small groups go); warm second calls [not run; ~500 s?]
        warp_study_round) run warp_study_round benchmarks/bench_engine.py --physics fast --task navigation --runs ${NAV_RUNS:-40} --duration 4 --impl warp --bucket-sets ${BUCKET_SETS:-warp warp32k} ;;  # the 80-run study's navigation round (40 runs: 30,000 diverse episodes of 4 s, the 19-hinge group about 22,000), in chunks of at most 16,384 (the default) and of 32,768 (one replicated body: +10 % steps/s over 16,384, session 17); warm second calls; then BUCKET_SETS="warp32k warp" for the order [not run; ~500 s?]
        warp_offload_nav24) run warp_offload_nav24 benchmarks/bench_engine.py --physics fast --task navigation --runs ${NAV_RUNS:-24} --duration 4 --impl warp --cpu-group-episodes ${OFFLOAD_EPISODES:-512 1536 512} ;;  # the study-sized round with its 20-hinge group (1,110 episodes, 8.95 s on the GPU) also on C MuJoCo (host_cost.py: 35.4 s on 15 workers beside 32.9 s left on the GPU). Session 30, H100: 43.7 s at 512, 34.7 s at 1,536 (host done at 23 s), 43.6 s at 512 again; 1,536 became the default [468 s on an H100]
        warp_round_hybrid) run warp_round_hybrid benchmarks/bench_engine.py --physics fast --runs 1 --duration 30 --once --impl warp --cpu-below 0 4 --cpu-group-episodes 0 ;;  # that round with every group on the GPU, then with groups of < 4 bodies on C MuJoCo beside it
        warp_round_rules) run warp_round_rules benchmarks/bench_engine.py --physics fast --task rotation --runs 8 --bodies 20 --duration 30 --once --impl warp --bucket-sets jax warp --cpu-group-episodes 0 512 ;;  # one rotation round of a later sweep generation's size (160 bodies x 30): the old and the Warp buckets, without and with cpu_group_episodes, in one process [~220 s cold]
        *) echo "unknown step $s" >&2; exit 2 ;;
    esac
done
find "$OUT" -name "*.xplane.pb" -delete  # profiler raw data; the Perfetto trace and summary stay
echo "== end $(date +%T)"
