#!/usr/bin/env bash
# Start the SPRBM node graph without ros2 launch, run the paper's scenario to the end, stop
# every process by PID (at the end, on error and on Ctrl-C), exit non-zero if any node failed.
#
#   start_graph.sh [--controller NAME] [--duration S] [--dt S] [--bag DIR]
#                  [--failed-motors LIST] [--timeout S] [--composed [--dds]] [--log-dir DIR] [--stats-file F]
#                  [--model FILE]
# NAME: a registered controller (python -m sprbm_control.registry lists them; default rft); its
# graph kind says which nodes run. --composed: every node in one process and executor, data
# topics delivered in-process; --dds: ... but through DDS, as between processes
set -uo pipefail

controller=rft duration=20 dt=0.001 bag="" failed="" timeout=2.0 composed=0 dds=0 logdir="" stats="" model=""
while [ $# -gt 0 ]; do
  case "$1" in
    --controller) controller="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --dt) dt="$2"; shift 2 ;;
    --bag) bag="$2"; shift 2 ;;
    --failed-motors) failed="$2"; shift 2 ;;
    --timeout) timeout="$2"; shift 2 ;;
    --composed) composed=1; shift ;;
    --dds) dds=1; shift ;;
    --log-dir) logdir="$2"; shift 2 ;;
    --stats-file) stats="$2"; shift 2 ;;
    --model) model="$2"; shift 2 ;;
    -h|--help) sed -n '2,8p' "$0"; exit 0 ;;
    *) echo "start_graph.sh: error: unknown option $1" >&2; exit 2 ;;
  esac
done
[ $dds = 1 ] && [ $composed = 0 ] && { echo "start_graph.sh: error: --dds goes with --composed (between processes DDS is the only way)" >&2; exit 2; }
[[ "$duration" =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "start_graph.sh: error: --duration must be a positive number" >&2; exit 2; }
[[ "$dt" =~ ^[0-9]*\.?[0-9]+(e-?[0-9]+)?$ ]] || { echo "start_graph.sh: error: --dt must be a positive number" >&2; exit 2; }
if [ -n "$bag" ] && [ -e "$bag" ]; then echo "start_graph.sh: error: bag folder $bag exists already" >&2; exit 2; fi

# DDS stays on loopback, in a domain of this run's own (README, "Network rule").
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 10 + $$ % 90 ))}"

here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/../../.." && pwd)
bin="${SPRBM_BIN:-$top/.venv/bin}"
[ -x "$bin/python" ] || { echo "start_graph.sh: error: no venv at $bin (run make setup)" >&2; exit 2; }
# the controller's graph kind (centralized, distributed, recursive) from the registry, the joint
# processes from the model's topology
kind=$("$bin/python" -m sprbm_control.registry "$controller" 2>&1) || { echo "start_graph.sh: $kind" >&2; exit 2; }
[ "$kind" = offline ] && { echo "start_graph.sh: error: controller $controller runs offline only (sprbm-experiment)" >&2; exit 2; }
[ -z "$model" ] || [ -f "$model" ] || { echo "start_graph.sh: error: no model file $model" >&2; exit 2; }
[ -z "$model" ] || model=$(cd "$(dirname "$model")" && pwd)/$(basename "$model")
joints=$("$bin/python" -m sprbm_sim.topology ${model:+"$model"}) || { echo "start_graph.sh: error: the model's topology: $joints" >&2; exit 2; }
logdir="${logdir:-$(mktemp -d -t sprbm-graph-XXXXXX)}"
mkdir -p "$logdir"
# the kernels compiled once, in one process, before the graph's processes load them
# (sprbm_bringup/compile_once.py; a no-op when the cache has them)
"$bin/python" -m sprbm_bringup.compile_once --controller "$controller" --dt "$dt" ${model:+--model "$model"} \
  2>"$logdir/compile_once.log" || { echo "start_graph.sh: error: compiling the kernels failed (log: $logdir/compile_once.log)" >&2; tail -3 "$logdir/compile_once.log" >&2; exit 2; }

pids=() names=()
start() {  # start NAME CMD...: a process of the graph, its output in the log folder
  local name="$1"; shift
  "$@" > "$logdir/$name.log" 2>&1 &
  pids+=($!); names+=("$name")
}
stop_all() {
  local i
  for i in "${!pids[@]}"; do kill -INT "${pids[$i]}" 2>/dev/null; done
  for _ in $(seq 50); do
    local alive=0
    for i in "${!pids[@]}"; do kill -0 "${pids[$i]}" 2>/dev/null && alive=1; done
    [ $alive = 0 ] && return
    sleep 0.1
  done
  for i in "${!pids[@]}"; do kill -KILL "${pids[$i]}" 2>/dev/null; done
}
trap 'stop_all' EXIT
trap 'echo "start_graph.sh: interrupted" >&2; exit 130' INT TERM

common=(-p "duration:=$duration" -p "dt:=$dt")
[ -n "$model" ] && common+=(-p "model_file:=$model")
[ -n "$bag" ] && common+=(-p "record:=true")     # the data publishers keep a history for the recorder
fm=()
[ -n "$failed" ] && fm=(-p "failed_motors:=[$(echo "$failed" | sed 's/\([^,]*\)/"\1"/g')]")

if [ $composed = 1 ]; then
  args=(--controller "$controller" --duration "$duration" --dt "$dt" --timeout "$timeout")
  [ -n "$bag" ] && args+=(--bag "$bag")
  [ -n "$failed" ] && args+=(--failed-motors "$failed")
  [ -n "$stats" ] && args+=(--stats-file "$stats")
  [ -n "$model" ] && args+=(--model "$model")
  [ $dds = 1 ] && args+=(--dds)
  start composed "$bin/sprbm-graph-composed" "${args[@]}"
  sim_pid=${pids[0]}
else
  expected=()
  if [ -n "$bag" ]; then
    start recorder "$bin/recorder" --ros-args -p "bag_path:=$bag" ${model:+-p "model_file:=$model"}; expected+=(recorder)
  fi
  start allocator "$bin/allocator" --ros-args "${common[@]}" -p "law:=$controller" "${fm[@]}"; expected+=(allocator)
  start bus_controller "$bin/bus_controller" --ros-args "${common[@]}" -p "law:=$controller"; expected+=(bus_controller)
  if [ "$kind" = centralized ]; then
    start centralized_controller "$bin/centralized_controller" --ros-args "${common[@]}" -p "controller:=$controller" "${fm[@]}"
    expected+=(centralized_controller)
  else
    for j in $joints; do
      start "joint_controller_$j" "$bin/joint_controller" --ros-args -r "__node:=joint_controller_$j" \
        "${common[@]}" -p "joint:=$j" -p "law:=$controller" "${fm[@]}"
      expected+=("joint_controller_$j")
    done
  fi
  list=$(printf '"%s",' "${expected[@]}"); list="[${list%,}]"
  simargs=(-p "command_timeout:=$timeout" -p "expected_nodes:=$list")
  [ -n "$stats" ] && simargs+=(-p "stats_file:=$stats")
  start simulator "$bin/simulator" --ros-args "${common[@]}" "${simargs[@]}"
  sim_pid=${pids[${#pids[@]}-1]}
fi
echo "start_graph.sh: ${#pids[@]} process(es), domain $ROS_DOMAIN_ID, logs in $logdir"

# Wait for the simulator (the end of the scenario); any other process that dies first is a failure.
# Meanwhile, the simulator's latest progress line (every 5 s of wall time): in place on a
# terminal, one line each otherwise.
simlog="$logdir/simulator.log"; [ $composed = 1 ] && simlog="$logdir/composed.log"
rc=0 shown="" tick=0
while kill -0 "$sim_pid" 2>/dev/null; do
  tick=$((tick + 1))
  if [ $((tick % 10)) = 0 ]; then
    line=$(grep -a -o 'progress: .*' "$simlog" 2>/dev/null | tail -1)
    if [ -n "$line" ] && [ "$line" != "$shown" ]; then
      if [ -t 1 ]; then printf '\r%s ' "$line"; else echo "$line"; fi
      shown="$line"
    fi
  fi
  for i in "${!pids[@]}"; do
    if [ "${pids[$i]}" != "$sim_pid" ] && ! kill -0 "${pids[$i]}" 2>/dev/null; then
      wait "${pids[$i]}"; code=$?
      echo "start_graph.sh: ${names[$i]} exited early with status $code (log: $logdir/${names[$i]}.log)" >&2
      tail -3 "$logdir/${names[$i]}.log" >&2
      rc=1
      break 2
    fi
  done
  sleep 0.2
done
if [ $rc = 0 ]; then
  wait "$sim_pid"; sim_rc=$?
  [ $sim_rc = 0 ] || { echo "start_graph.sh: simulator exited with status $sim_rc" >&2; tail -5 "$logdir/simulator.log" "$logdir/composed.log" 2>/dev/null >&2; rc=1; }
fi
[ -n "$shown" ] && [ -t 1 ] && echo
stop_all
for i in "${!pids[@]}"; do
  [ "${pids[$i]}" = "$sim_pid" ] && continue
  wait "${pids[$i]}" 2>/dev/null; code=$?
  if [ $code != 0 ] && [ $code != 130 ]; then
    echo "start_graph.sh: ${names[$i]} exited with status $code" >&2; rc=1
  fi
done
trap - EXIT
[ $rc = 0 ] && echo "start_graph.sh: done${bag:+, bag in $bag}"
exit $rc
