#!/usr/bin/env bash
# Plant the bugs of issue 16 one at a time in a copy of this checkout and run the tests that
# must catch each (docs/testing.md). Prints KILLED (a test failed: good) or SURVIVED per bug.
#   bash scripts/plant_bugs.sh            # all of them: ~1 min when each is caught (-x), longer when not
#   bash scripts/plant_bugs.sh summary    # only the bugs whose line mentions "summary"
set -u
root=$(cd "$(dirname "$0")/.." && pwd)
python=${PYTHON:-$root/.venv/bin/python}
only=${1:-}
copy=$(mktemp -d)
trap 'rm -rf "$copy"' EXIT
(cd "$root" && git ls-files -z --cached --others --exclude-standard | xargs -0 tar cf - 2>/dev/null) | (cd "$copy" && tar xf -)
cd "$copy"
survived=0

plant() {  # FILE OLD NEW TEST...: replace the one line OLD by NEW, run the tests, put it back
  local file=$1 old=$2 new=$3; shift 3
  [[ -n "$only" && "$file $old" != *"$only"* ]] && return
  cp "$file" "$file.orig"
  if ! "$python" - "$file" "$old" "$new" <<'PY'
import sys
path, old, new = sys.argv[1:]
text = open(path).read()
if text.count(old) != 1:
    sys.exit(f"cannot plant: {old!r} occurs {text.count(old)} times in {path}")
open(path, "w").write(text.replace(old, new))
PY
  then survived=1; return; fi
  "$python" -m pytest -q -x -rf -p no:cacheprovider "$@" > log.txt 2>&1
  case $? in
    0) echo "SURVIVED  $file: $old -> $new  ($*)"; survived=1 ;;
    1) echo "KILLED    $file: $old -> $new  by $(grep -m1 -o 'FAILED [^ ]*' log.txt | cut -c8-)" ;;
    *) echo "ERROR     $file: the tests did not run ($*):"; tail -3 log.txt; survived=1 ;;
  esac
  mv "$file.orig" "$file"
}

plant lbw/bench/episode.py "if hit and self.suite.end_on_collision:" "if hit and not self.suite.end_on_collision:" tests/bench/test_episode.py
plant lbw/bench/episode.py "self.timeout = suite.timeout(self.route.length) if" "self.timeout = 10 * suite.timeout(self.route.length) if" tests/bench/test_episode.py
plant lbw/bench/summary.py '"timeout_rate": rate(Outcome.TIMEOUT),' '"timeout_rate": rate(Outcome.COLLISION),' tests/bench/test_summary.py
plant lbw/bench/runner.py '"model": model_id,' '"model": "any",' tests/bench/test_bench.py
plant lbw/bench/runner.py '"model": model_id,' '"model": "any",' tests/test_pipeline.py -k tiny
plant lbw/data/samples.py "    steps = np.arange(1, cfg.waypoints + 1) * cfg.waypoint_step" "    steps = np.arange(1, cfg.waypoints + 1) * 3" tests/data/test_data.py
plant lbw/train/bc.py "    dataset.relabel(rows, labels)" "    pass  # dataset.relabel(rows, labels)" tests/train/test_train.py
plant lbw/bench/episode.py "goal_radius=suite.success_radius" "goal_radius=5.0" tests/bench/test_episode.py
exit $survived
