#!/usr/bin/env bash
# The robustness matrix of issue 15 item 8: `feedopt demo` for every seed and machine file,
# and one table of the results.
#
#   benches/robustness.sh [OUT_DIR] [-- DEMO_ARGS...]
#
# SEEDS (default "1 2 3 4 5") and MACHINES (default "samples/nomad3.json
# samples/stiff_fast.json") choose the runs; FEEDOPT (default target/release/feedopt, built
# with `cargo build --release` when missing) is the binary; TABLE_ONLY=1 runs nothing and
# tabulates the runs already in OUT_DIR (e.g. after runs made in parallel, each with its own
# SEEDS and MACHINES and the same OUT_DIR). Each run's demo goes to
# OUT_DIR/<machine>_seed<N>/ (default OUT_DIR: robustness/); DEMO_ARGS are passed on (e.g.
# `-- --optimizer best`); every demo gets `--oracle --oracle-repeats R` unless ORACLE=0, with
# R = ORACLE_REPEATS (default 3, the oracle issue 15 measures against; 1 is the σ = 0 oracle at
# a third of the cost). It then writes
# OUT_DIR/robustness.json (one object per run, part and strategy: the summary.json row with
# seed and machine) and OUT_DIR/robustness.md (per run and part: pass-to-pass against
# level-to-level, the paper's margin, violations and what the models expected of them
# (`expected_violations`), the last level against the oracle, the
# lowest 3σ coverage of an optimized pass, of its points' own bounds and of the constraint,
# the finishing bound's half-width, and the calibration z sd of contour error and torque over
# the optimized passes) and OUT_DIR/calibration.md (pass-to-pass, per machine, part, class and
# the class's first optimized pass against its later ones: the measured rows standardized by
# their points' own bands, z = (measured − mean) / σ, pooled; a calibrated σ gives z sd ≈ 1,
# under 1 a band wider than the errors it covers, over 1 a narrower one). Needs jq.
set -euo pipefail
cd "$(dirname "$0")/.."

out=robustness
if [ $# -gt 0 ] && [ "$1" != "--" ]; then
  out=$1
  shift
fi
[ "${1:-}" = "--" ] && shift
seeds=${SEEDS:-1 2 3 4 5}
machines=${MACHINES:-samples/nomad3.json samples/stiff_fast.json}
feedopt=${FEEDOPT:-target/release/feedopt}
oracle="--oracle --oracle-repeats ${ORACLE_REPEATS:-3}"
[ "${ORACLE:-1}" = 0 ] && oracle=
command -v jq >/dev/null || { echo "robustness.sh: needs jq" >&2; exit 2; }
[ -x "$feedopt" ] || cargo build --release
mkdir -p "$out"

if [ -z "${TABLE_ONLY:-}" ]; then
  for machine in $machines; do
    name=$(basename "$machine" .json)
    for seed in $seeds; do
      dir="$out/${name}_seed$seed"
      echo "robustness: $name seed $seed -> $dir" >&2
      "$feedopt" demo --machine "$machine" --seed "$seed" --out "$dir" $oracle "$@" > "$dir.txt"
    done
  done
fi

# One object per run, part and strategy, over every run in OUT_DIR.
for summary in "$out"/*_seed*/summary.json; do
  name=$(basename "$(dirname "$summary")")
  jq --arg m "${name%_seed*}" '.seed as $s | .wall_time_s as $w | .oracle_repeats as $r
    | .parts[] | {machine: $m, seed: $s, demo_wall_time_s: $w, oracle_repeats: $r} + .' "$summary"
done | jq -s 'sort_by(.machine, .seed)' > "$out/robustness.json"

# The table: per run and part, pass-to-pass (p2p) against level-to-level (l2l).
jq -r '
  def f1: if . == null then "-" else (. * 10 | round / 10 | tostring) end;
  def f3: if . == null then "-" else (. * 1000 | round / 1000 | tostring) end;
  def paper: {"airfoil": "16.4", "tensile": "13.1", "gear": "12.6"}[.];
  def f2: if . == null then "-" else (. * 100 | round / 100 | tostring) end;
  "| machine | seed | part | p2p s | l2l s | p2p vs l2l % (paper) | violations p2p / l2l (expected) | last level p2p vs oracle % (confirmed) | min optimized coverage p2p | min constraint coverage p2p | finishing half-width µm p2p | z sd contour / torque p2p | fallbacks p2p |",
  "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
  (group_by([.machine, .seed, .part])[]
   | (map(select(.strategy == "pass-to-pass"))[0]) as $p
   | (map(select(.strategy == "level-to-level"))[0]) as $l
   | "| \($p.machine) | \($p.seed) | \($p.part) | \($p.total_time_s | f1) | \($l.total_time_s | f1) | \(100 * ($l.total_time_s - $p.total_time_s) / $l.total_time_s | f1) (\($p.part | paper)) | \($p.violations) / \($l.violations) (\($p.expected_violations | f2) / \($l.expected_violations | f2)) | \($p.last_level_vs_oracle | f1) (\($p.oracle_last_level_confirmed // "-")/\($p.oracle_last_level_passes // "-")) | \($p.min_optimized_bound_coverage | f3) | \($p.min_optimized_constraint_coverage | f3) | \($p.finishing_bound_half_width_um | f1) | \($p.optimized_calibration.contour_error.z_sd | f2) / \($p.optimized_calibration.torque.z_sd | f2) | \($p.fallbacks) |")
' "$out/robustness.json" > "$out/robustness.md"
cat "$out/robustness.md"

# Calibration per class: every optimized pass of every pass-to-pass campaign, the first of its
# class in its campaign apart from the later ones, each quantity's z pooled over their points.
for report in "$out"/*_seed*/*_pass-to-pass/report.json; do
  [ -f "$report" ] || continue
  run=$(basename "$(dirname "$(dirname "$report")")")
  jq --arg m "${run%_seed*}" '.part as $part
    | [.passes[] | select(.mode == "optimized" and .calibration != null)]
    | group_by(.class)[] | sort_by(.id) | to_entries[]
    | {machine: $m, part: $part, class: .value.class,
       pass: (if .key == 0 then "first" else "later" end), calibration: .value.calibration}' \
    "$report"
done | jq -s -r '
  def pool: (map(.points) | add) as $n
    | if $n == 0 then null else
        (map(.points * .z_mean) | add / $n) as $m
        | {mean: $m, sd: ((map(.points * (.z_sd * .z_sd + .z_mean * .z_mean)) | add / $n)
                          - $m * $m | if . < 0 then 0 else . end | sqrt)} end;
  def f2: if . == null then "-" else (. * 100 | round / 100 | tostring) end;
  def cell: if . == null then "-" else "\(.mean | f2) / \(.sd | f2)" end;
  "| machine | part | class | pass | passes | contour error z mean / sd | torque z mean / sd |",
  "|---|---|---|---|---|---|---|",
  (group_by([.machine, .part, .class, .pass])[]
   | "| \(.[0].machine) | \(.[0].part) | \(.[0].class) | \(.[0].pass) | \(length) | \(map(.calibration.contour_error) | pool | cell) | \(map(.calibration.torque) | pool | cell) |")
' > "$out/calibration.md"
cat "$out/calibration.md"
