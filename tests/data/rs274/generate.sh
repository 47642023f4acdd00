#!/usr/bin/env bash
# Regenerate the LinuxCNC reference fixtures in this directory.
#
#   tests/data/rs274/generate.sh            # all corpus files + probes/*.ngc
#   RS274=/path/to/rs274 tests/data/rs274/generate.sh
#
# For every file /work/shared/corpus/<path> (found as ../../../../shared/corpus
# relative to this script) it writes <this dir>/<path with / replaced by __>.canon,
# and for every probes/<name>.ngc it writes probes/<name>.canon.
#
# Each .canon file is rs274's stdout verbatim, followed by trailer lines:
#   # stderr: <line>        every stderr line of rs274 except its "executing" banner
#   # error-line: L[,L2..]  (only on failure) 1-based source line(s) whose text equals
#                           the block text rs274 reported for the error
#   # exit: N <message>     ALWAYS the last line: rs274's exit status (0 ok, 1 error,
#                           124 = killed by timeout) and the error message (empty if ok)
#
# rs274 rewrites its parameter (.var) file on exit, so each run gets a private copy.
# Needs: rs274 from Debian package linuxcnc-uspace (apt-get install -y linuxcnc-uspace).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
corpus="$(cd "$here/../../../../shared/corpus" 2>/dev/null && pwd || true)"

rs274="${RS274:-}"
if [[ -z "$rs274" ]]; then
  if command -v rs274 >/dev/null 2>&1; then rs274="$(command -v rs274)"
  else rs274=/usr/bin/rs274; fi
fi
[[ -x "$rs274" ]] || { echo "rs274 not found (apt-get install -y linuxcnc-uspace)" >&2; exit 2; }

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# error_line SRC TBL MSG TEXT: the 1-based source line of the error rs274 reported.
# rs274 prints the offending block's text but not its line number, so: take the lines
# whose text (CR stripped) equals TEXT; for "File ended ..." it is the last of them;
# otherwise the first L for which the file cut after line L gives the same message and
# block text (exact for straight-line programs). If that proves nothing, all candidates
# are listed followed by " (ambiguous)"; "?" if no line matches.
error_line() {
  local src="$1" tbl="$2" msg="$3" text="$4" cands L d="$work/cut"
  cands="$(T="$text" awk '{ sub(/\r$/, "") } $0 == ENVIRON["T"] { print NR }' "$src")"
  [[ -n "$cands" ]] || { echo "?"; return; }
  if [[ "$msg" == "File ended with no percent sign or program end" ]]; then
    tail -n1 <<<"$cands"; return
  fi
  [[ $(wc -l <<<"$cands") -eq 1 ]] && { echo "$cands"; return; }
  for L in $cands; do
    rm -rf "$d"; mkdir -p "$d"
    cp "$here/rs274.var" "$d/rs274.var"
    cp "$tbl" "$d/tool.tbl"
    head -n "$L" "$src" >"$d/cut.ngc"
    ( cd "$d" && exec timeout 20 "$rs274" -g -t "$d/tool.tbl" -v "$d/rs274.var" "$d/cut.ngc" \
          </dev/null >/dev/null 2>"$d/stderr" ) || true
    if [[ "$(grep -v -x executing "$d/stderr" | tail -n2)" == "$(printf '%s\n%s' "$msg" "$text")" ]]; then
      echo "$L"; return
    fi
  done
  echo "$(paste -sd, <<<"$cands") (ambiguous)"
}

# run_one SRC OUT [TOOLTABLE]
run_one() {
  local src="$1" out="$2" tbl="${3:-$here/tool.tbl}"
  local d="$work/run"
  rm -rf "$d"; mkdir -p "$d"
  cp "$here/rs274.var" "$d/rs274.var"
  cp "$tbl" "$d/tool.tbl"   # private copy too, in case G10 L1/L10 write it back
  local rc=0
  # -g: batch mode (no start menu on stdin); default -n 2: stop at first error.
  # stdin is /dev/null so nothing can ever block on input; timeout guards endless loops.
  ( cd "$d" && exec timeout 20 "$rs274" -g -t "$d/tool.tbl" -v "$d/rs274.var" "$src" \
        </dev/null >"$d/stdout" 2>"$d/stderr" ) || rc=$?
  local msg="" text=""
  # stderr: the "executing" banner, any (print,...) output, and on an error (driver.cc
  # report_error, after which rs274 stops) the error text then the offending block's text.
  mapfile -t errl < <(grep -v -x 'executing' "$d/stderr" || true)
  local n=${#errl[@]}
  if [[ $rc -ne 0 ]]; then
    if [[ $rc -eq 124 ]]; then msg="timeout after 20 s"
    elif (( n >= 2 )); then msg="${errl[n-2]}"; text="${errl[n-1]}"
    elif (( n == 1 )); then msg="${errl[0]}"; fi
  fi
  {
    cat "$d/stdout"
    local l
    for l in "${errl[@]+"${errl[@]}"}"; do printf '# stderr: %s\n' "$l"; done
    if [[ $rc -ne 0 && $rc -ne 124 ]]; then
      # 1-based source line of the block rs274 reported (see error_line)
      printf '# error-line: %s\n' "$(error_line "$src" "$tbl" "$msg" "$text")"
    fi
    printf '# exit: %d %s\n' "$rc" "$msg"
  } >"$out"
  printf '%-4s %s\n' "$rc" "${out#"$here/"}"
}

if [[ -n "$corpus" ]]; then
  while IFS= read -r -d '' f; do
    rel="${f#"$corpus/"}"
    run_one "$f" "$here/${rel//\//__}.canon"
  done < <(find "$corpus" -type f ! -name '*.md' -print0 | sort -z)
else
  echo "warning: corpus not found at $here/../../../../shared/corpus; probes only" >&2
fi

for p in "$here"/probes/*.ngc; do
  [[ -e "$p" ]] || continue
  tbl="$here/tool.tbl"
  # a probe may ask for another tool table with a first-line comment "(tooltable: NAME)"
  t="$(head -n1 "$p" | sed -n 's/^(tooltable: *\([^) ]*\) *).*/\1/p')"
  [[ -n "$t" ]] && tbl="$here/$t"
  run_one "$p" "${p%.ngc}.canon" "$tbl"
done
