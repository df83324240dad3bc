#!/usr/bin/env bash
# Start the SPRBM node graph without ros2 launch, run the paper's scenario to the end, stop
# every process by PID (at the end, on error and on Ctrl-C), exit non-zero if any node failed.
#
#   start_graph.sh [--controller NAME] [--duration S] [--dt S] [--bag DIR]
#                  [--failed-motors LIST] [--timeout S] [--composed [--dds]] [--log-dir DIR] [--stats-file F]
#                  [--model FILE] [--gains FILE] [--respawn] [--netns] [--namespace NS]
#                  [--placement split|paired] [--group NODE,NODE...]... [--recorder-nice N]
#                  [--realtime [--tick-log DIR]] [--history FILE] [--params-file FILE] [--stages LIST] [--t-track S]
#                  [--capture FILE] [--ros-args ARGS...]
# NAME: a registered controller (python -m sprbm_control.registry lists them; default rft); its
# graph kind says which nodes run. --gains: the controllers' gains (a gains file, e.g. from
# sprbm-experiment tune). --composed: every node in one process and executor, data
# topics delivered in-process; --dds: ... but through DDS, as between processes. --respawn: a
# controller, the bus controller or the allocator that dies is started again (at most 5 times
# each; the simulator applies the safe policy meanwhile) instead of ending the run. --netns (root,
# multi-process only): the graph spread over three hosts as a spacecraft would spread it over
# boards: the simulator and recorder, the joint controllers, the bus controller and allocator
# each in a network namespace of their own, joined by veth pairs to a bridge in a fourth
# (10.213.0.0/24, no route anywhere else), DDS over UDP on that subnet only; all removed at the end.
# --namespace NS: every node in /NS (its topics /NS/..., its clock /NS/clock, the simulator's TF
# frames prefixed NS/), so that two robots share a domain. --ros-args ARGS...: the rest of the
# line is given to every node (remappings, parameters, --log-level), as ros2 run would.
# --placement (multi-process): which nodes share a process, from the graph's description: split
# (default) every node its own; paired the allocator in the simulator's and the bus controller
# beside the controller next to the bus (python -m sprbm_control.graph CONTROLLER --placement
# paired lists them; docs/performance.md, "Placement"). --group A,B (repeatable): these nodes in
# one process (sprbm-graph-composed --group), over DDS like the others. --recorder-nice N: the
# recorder's nice value (default 10: control before logging; 0 = as the others).
# --realtime: free-running, as it would fly: the simulator integrates on the wall clock and every
# controller runs on its own timer at the control period on the newest messages (default
# lockstep: every step waits for its commands); --timeout is then the age (wall s) past which a
# command gives way to the safe policy (default 0.1 s; docs/node-graph.md, "Free-running").
# --tick-log DIR (with --realtime): every node writes its tick log there at the end (made if
# missing; per tick the step of each input it used), which the delay model replays
# (sprbm_bringup.delayed.replay, docs/delay.md).
# --stages LIST: Fig. 6's stages (1, 1,2, 1,2,3, or 3: the capture alone; default 1), --t-track S
# the tracking stage's end (default 10 s per stage), --capture FILE a capture file (a target and
# the contact; stage 3 without one: the package's stage-3 target), as sprbm-experiment's options:
# with a capture the simulator integrates the target and the contact and publishes target_state
# and contact_state (the ground truth).
# --history FILE: the simulator writes the run's history there at the end (.npz: per step q,
# the commands applied, their age).
# --params-file FILE: a parameter file read after the package's config/sprbm.yaml (its values win;
# a node's own keys go there). Every node gets the package's file, FILE, then this script's
# options (the simulator's in a file of their own, written to the log folder, since a file's
# per-node section outranks a plain -p), then --ros-args, which every node gets: only the shared
# keys of the /** section belong there (another name ends the nodes that do not take it). The nodes are
# those of the graph's description (python -m sprbm_control.graph CONTROLLER lists them), each
# started as by hand (docs/node-graph.md, "By hand, and the parameters").
set -uo pipefail

controller=rft duration="" dt=0.001 bag="" failed="" timeout="" realtime=0 ticklog="" history="" composed=0 dds=0 logdir="" stats="" model="" gains="" respawn=0 netns=0
namespace="" extra=() params="" groups=() place=split recorder_nice=10 stages=1 t_track=0 capture=""
while [ $# -gt 0 ]; do
  case "$1" in
    --controller) controller="$2"; shift 2 ;;
    --duration) duration="$2"; shift 2 ;;
    --dt) dt="$2"; shift 2 ;;
    --bag) bag="$2"; shift 2 ;;
    --failed-motors) failed="$2"; shift 2 ;;
    --timeout) timeout="$2"; shift 2 ;;
    --composed) composed=1; shift ;;
    --realtime) realtime=1; shift ;;
    --history) history="$2"; shift 2 ;;
    --tick-log) ticklog="$2"; shift 2 ;;
    --dds) dds=1; shift ;;
    --log-dir) logdir="$2"; shift 2 ;;
    --stats-file) stats="$2"; shift 2 ;;
    --model) model="$2"; shift 2 ;;
    --gains) gains="$2"; shift 2 ;;
    --respawn) respawn=1; shift ;;
    --netns) netns=1; shift ;;
    --namespace) namespace="${2#/}"; shift 2 ;;
    --params-file) params="$2"; shift 2 ;;
    --group) groups+=("$2"); shift 2 ;;
    --placement) place="$2"; shift 2 ;;
    --recorder-nice) recorder_nice="$2"; shift 2 ;;
    --stages) stages="$2"; shift 2 ;;
    --t-track) t_track="$2"; shift 2 ;;
    --capture) capture="$2"; shift 2 ;;
    --ros-args) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,/^set -uo/{/^#/s/^# \{0,1\}//p}' "$0"; exit 0 ;;
    *) echo "start_graph.sh: error: unknown option $1" >&2; exit 2 ;;
  esac
done
[ -z "$timeout" ] && { [ $realtime = 1 ] && timeout=0.1 || timeout=2.0; }
[ -n "$ticklog" ] && [ $realtime = 0 ] && { echo "start_graph.sh: error: --tick-log goes with --realtime (lockstep ticks are the steps)" >&2; exit 2; }
if [ -n "$ticklog" ]; then mkdir -p "$ticklog" || exit 2; ticklog=$(readlink -f "$ticklog"); fi
[ $netns = 1 ] && [ $composed = 1 ] && { echo "start_graph.sh: error: --netns spreads the processes of the multi-process graph; not with --composed" >&2; exit 2; }
[ $dds = 1 ] && [ $composed = 0 ] && { echo "start_graph.sh: error: --dds goes with --composed (between processes DDS is the only way)" >&2; exit 2; }
[[ "$recorder_nice" =~ ^[0-9]+$ ]] && [ "$recorder_nice" -le 19 ] || { echo "start_graph.sh: error: --recorder-nice must be 0 to 19" >&2; exit 2; }
# the default duration: the tracking stage (t_track, or 10 s per stage) and a 10 s stable stage
[ -z "$duration" ] && duration=$(awk -v t="${t_track:-0}" -v n="$(echo "${stages:-1}" | tr ',' '\n' | wc -l)" \
  'BEGIN { print (t > 0 ? t : 10 * n) + 10 }')
[[ "$duration" =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "start_graph.sh: error: --duration must be a positive number" >&2; exit 2; }
[[ "$dt" =~ ^[0-9]*\.?[0-9]+(e-?[0-9]+)?$ ]] || { echo "start_graph.sh: error: --dt must be a positive number" >&2; exit 2; }
[[ "$stages" =~ ^(1|1,2|1,2,3|3)$ ]] || { echo "start_graph.sh: error: --stages must be 1, 1,2, 1,2,3 or 3" >&2; exit 2; }
[[ "$t_track" =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "start_graph.sh: error: --t-track must be a non-negative number" >&2; exit 2; }
[ -z "$capture" ] || [ -f "$capture" ] || { echo "start_graph.sh: error: --capture: no such file $capture" >&2; exit 2; }
[ -z "$namespace" ] || [[ "$namespace" =~ ^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$ ]] || \
  { echo "start_graph.sh: error: --namespace must be a ROS 2 namespace (letters, digits, _ and /), got $namespace" >&2; exit 2; }
if [ -n "$bag" ] && [ -e "$bag" ]; then echo "start_graph.sh: error: bag folder $bag exists already" >&2; exit 2; fi

# DDS stays on loopback, in a domain of this run's own (README, "Network rule").
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( 10 + $$ % 90 ))}"

# Where the nodes are: SPRBM_BIN (a folder with python and every node), else the source tree's
# .venv (make setup), else a sourced ROS workspace (colcon build; the nodes in
# <prefix>/lib/<package>/, as ros2 run finds them, on AMENT_PREFIX_PATH), with the python
# they were installed for (their first line).
here=$(cd "$(dirname "$0")" && pwd)
top=$(cd "$here/../../.." && pwd)
declare -A pkg_of=([simulator]=sprbm_sim [recorder]=sprbm_bringup [sprbm-graph-composed]=sprbm_bringup)
bin="${SPRBM_BIN:-}"
[ -z "$bin" ] && [ -x "$top/.venv/bin/python" ] && [ -x "$top/.venv/bin/simulator" ] && bin="$top/.venv/bin"
node() {  # node EXECUTABLE [PACKAGE]: the path of a node's executable
  if [ -n "$bin" ]; then echo "$bin/$1"; return; fi
  local p prefixes pkg="${2:-${pkg_of[$1]}}"
  IFS=: read -ra prefixes <<< "${AMENT_PREFIX_PATH:-}"
  for p in "${prefixes[@]}"; do
    [ -x "$p/lib/$pkg/$1" ] && { echo "$p/lib/$pkg/$1"; return; }
  done
  echo "/nonexistent/$1"
}
if [ -n "$bin" ]; then
  python="$bin/python"
else
  sim=$(node simulator)
  [ -x "$sim" ] || { echo "start_graph.sh: error: no nodes found: no venv at $top/.venv (run make setup) and no sourced workspace with sprbm_sim on AMENT_PREFIX_PATH" >&2; exit 2; }
  python=$(head -1 "$sim" | sed 's/^#! *//; s/ .*//')
fi
[ -x "$python" ] || { echo "start_graph.sh: error: no python at $python" >&2; exit 2; }
# the controller's nodes from the graph's description (its kind in the registry, the model's topology)
[ -z "$model" ] || [ -f "$model" ] || { echo "start_graph.sh: error: no model file $model" >&2; exit 2; }
[ -z "$model" ] || model=$(cd "$(dirname "$model")" && pwd)/$(basename "$model")
[ -z "$gains" ] || [ -f "$gains" ] || { echo "start_graph.sh: error: no gains file $gains" >&2; exit 2; }
[ -z "$gains" ] || gains=$(cd "$(dirname "$gains")" && pwd)/$(basename "$gains")
describe() {  # describe ARGS...: the graph's description (python -m sprbm_control.graph), or exit 2 with its error
  local err out
  err=$(mktemp -t sprbm-graph-XXXXXX.err)
  out=$("$python" -m sprbm_control.graph "$controller" ${model:+"$model"} "$@" 2>"$err") || \
    { echo "start_graph.sh: error: $(sed 's/^error: //' "$err" | tail -1)" >&2; rm -f "$err"; exit 2; }
  rm -f "$err"
  printf '%s\n' "$out"
}
graph=$(describe) || exit 2
if [ "$place" != split ]; then
  [ $composed = 1 ] && { echo "start_graph.sh: error: --placement places the nodes of the multi-process graph; not with --composed" >&2; exit 2; }
  placed=$(describe --placement "$place") || exit 2
  mapfile -t -O ${#groups[@]} groups <<< "$placed"
fi
# --group: each node of the graph (or the simulator) in one group at most
declare -A group_of=()
[ ${#groups[@]} -gt 0 ] && [ $composed = 1 ] && { echo "start_graph.sh: error: --group places nodes of the multi-process graph; not with --composed" >&2; exit 2; }
[ ${#groups[@]} -gt 0 ] && [ $netns = 1 ] && { echo "start_graph.sh: error: --netns places every node on its host; not with --group or --placement" >&2; exit 2; }
for g in "${!groups[@]}"; do
  IFS=, read -ra members <<< "${groups[$g]}"
  [ ${#members[@]} -gt 0 ] || { echo "start_graph.sh: error: --group: no node named" >&2; exit 2; }
  for m in "${members[@]}"; do
    if [ "$m" != simulator ] && ! awk -v m="$m" '$1 == m { found = 1 } END { exit !found }' <<< "$graph"; then
      echo "start_graph.sh: error: --group: no node $m in $controller's graph (simulator, $(cut -d' ' -f1 <<< "$graph" | paste -sd, | sed 's/,/, /g'))" >&2; exit 2
    fi
    [ -n "${group_of[$m]:-}" ] && { echo "start_graph.sh: error: --group: node $m in two groups" >&2; exit 2; }
    group_of[$m]=$g
  done
done
# the graph's parameter file, the package's (source tree or install/), and --params-file after it
cfg=""
for c in "$here/../config/sprbm.yaml" "$here/../../share/sprbm_bringup/config/sprbm.yaml"; do
  [ -f "$c" ] && { cfg=$(cd "$(dirname "$c")" && pwd)/sprbm.yaml; break; }
done
[ -n "$cfg" ] || { echo "start_graph.sh: error: no parameter file config/sprbm.yaml beside $here" >&2; exit 2; }
if [ -n "$params" ]; then
  [ -f "$params" ] || { echo "start_graph.sh: error: no parameter file $params" >&2; exit 2; }
  params=$(cd "$(dirname "$params")" && pwd)/$(basename "$params")
fi
logdir="${logdir:-$(mktemp -d -t sprbm-graph-XXXXXX)}"
mkdir -p "$logdir"
# the kernels compiled once, in one process, before the graph's processes load them
# (sprbm_bringup/compile_once.py; a no-op when the cache has them)
"$python" -m sprbm_bringup.compile_once --controller "$controller" --dt "$dt" ${model:+--model "$model"} \
  2>"$logdir/compile_once.log" || { echo "start_graph.sh: error: compiling the kernels failed (log: $logdir/compile_once.log)" >&2; tail -3 "$logdir/compile_once.log" >&2; exit 2; }

pids=() names=() cmds=() restarts=()
host_of() {  # host_of NAME: the command words that place a node on its host (--netns), or none
  [ $netns = 1 ] || return 0
  local h=sim
  case "$1" in joint_controller_*) h=joints ;; bus_controller|allocator) h=bus ;; esac
  printf '%s\n' ip netns exec "$ns_prefix-$h" env ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET \
    FASTDDS_BUILTIN_TRANSPORTS=UDPv4 "ROS_STATIC_PEERS=10.213.0.1;10.213.0.2;10.213.0.3"
}
start() {  # start NAME CMD...: a process of the graph (on its host), its output in the log folder
  local name="$1"; shift
  local place=()
  mapfile -t place < <(host_of "$name")
  set -- "${place[@]}" "$@"
  "$@" > "$logdir/$name.log" 2>&1 &
  pids+=($!); names+=("$name"); cmds+=("$(printf '%q ' "$@")"); restarts+=(0)
}
ns_prefix="sprbm$$" made_ns=()
netns_up() {  # three hosts and a bridge; addresses 10.213.0.1-3
  local i=1 h
  ip netns add "$ns_prefix-br" && made_ns+=("$ns_prefix-br") || return 1
  ip -n "$ns_prefix-br" link add br0 type bridge && ip -n "$ns_prefix-br" link set br0 up || return 1
  for h in sim joints bus; do
    ip netns add "$ns_prefix-$h" && made_ns+=("$ns_prefix-$h") || return 1
    ip link add "v$$$i" netns "$ns_prefix-$h" type veth peer name "p$i" netns "$ns_prefix-br" || return 1
    ip -n "$ns_prefix-$h" addr add "10.213.0.$i/24" dev "v$$$i" && ip -n "$ns_prefix-$h" link set "v$$$i" up &&
      ip -n "$ns_prefix-$h" link set lo up && ip -n "$ns_prefix-br" link set "p$i" master br0 &&
      ip -n "$ns_prefix-br" link set "p$i" up || return 1
    i=$((i + 1))
  done
}
netns_down() {
  local n
  for n in "${made_ns[@]}"; do ip netns del "$n" 2>/dev/null; done
  made_ns=()
}
# SIGINT to every node but the recorder, then (once they are gone, or after 8 s) to the recorder,
# which takes what has reached it before it closes the bag; SIGKILL to any left after 8 s more.
# (A node whose teardown hangs ends itself after 3 s with its own status: ros.spin_node's watchdog.)
in_pass() {   # node $1 (an index) is stopped in pass $2: "rest" (all but the recorder) or "recorder"
  if [ "${names[$1]}" = recorder ]; then [ "$2" = recorder ]; else [ "$2" = rest ]; fi
}
stop_group() {
  local i
  for i in "${!pids[@]}"; do in_pass "$i" "$1" && kill -INT "${pids[$i]}" 2>/dev/null; done
  for _ in $(seq 80); do
    local alive=0
    for i in "${!pids[@]}"; do in_pass "$i" "$1" && kill -0 "${pids[$i]}" 2>/dev/null && alive=1; done
    [ $alive = 0 ] && return
    sleep 0.1
  done
}
killed=()
stop_all() {
  local i
  stop_group rest
  stop_group recorder
  for i in "${!pids[@]}"; do kill -KILL "${pids[$i]}" 2>/dev/null && killed[$i]=1; done
}
trap 'stop_all; netns_down' EXIT
if [ $netns = 1 ]; then
  netns_up || { echo "start_graph.sh: error: cannot make the network namespaces (--netns needs root and ip netns)" >&2; exit 2; }
  echo "start_graph.sh: hosts $ns_prefix-sim (10.213.0.1: simulator, recorder), $ns_prefix-joints (10.213.0.2), $ns_prefix-bus (10.213.0.3: bus controller, allocator)"
fi
trap 'echo "start_graph.sh: interrupted" >&2; exit 130' INT TERM

# what every node gets on its command line, in this order (a later value wins): the parameter
# file, its namespace (and the robot's own /clock), the graph's shared parameters from this
# script's options, the node's own, then the passed-through --ros-args
pre=(--params-file "$cfg")
[ -n "$params" ] && pre+=(--params-file "$params")
[ -n "$namespace" ] && pre+=(-r "__ns:=/$namespace" -r "/clock:=clock")
shared=(-p "duration:=$duration" -p "dt:=$dt" -p "law:=$controller")
[ -n "$model" ] && shared+=(-p "model_file:=$model")
[ -n "$bag" ] && shared+=(-p "record:=true")     # the data publishers keep a history for the recorder
[ -n "$gains" ] && shared+=(-p "gains_file:=$gains")
[ -n "$failed" ] && shared+=(-p "failed_motors:=[$(echo "$failed" | sed 's/\([^,]*\)/"\1"/g')]")
[ $realtime = 1 ] && shared+=(-p "realtime:=true")
[ -n "$ticklog" ] && shared+=(-p "tick_log:=$ticklog")
# the scenario's stages and capture: every node plans the same desired motion from them
scen=(-p "stages:=$stages" -p "t_track:=$t_track")
[ -n "$capture" ] && scen+=(-p "capture:=$(readlink -f "$capture")")
shared+=("${scen[@]}")

if [ $composed = 1 ]; then
  args=(--controller "$controller" --duration "$duration" --dt "$dt" --timeout "$timeout")
  [ -n "$bag" ] && args+=(--bag "$bag")
  [ -n "$failed" ] && args+=(--failed-motors "$failed")
  [ -n "$stats" ] && args+=(--stats-file "$stats")
  [ -n "$history" ] && args+=(--history "$history")
  [ -n "$model" ] && args+=(--model "$model")
  [ -n "$gains" ] && args+=(--gains "$gains")
  [ $dds = 1 ] && args+=(--dds)
  [ $realtime = 1 ] && args+=(--realtime)
  [ -n "$ticklog" ] && args+=(--tick-log "$ticklog")
  [ -n "$namespace" ] && args+=(--frame-prefix "$namespace/")
  start composed "$(node sprbm-graph-composed)" "${args[@]}" --ros-args "${pre[@]}" "${scen[@]}" "${extra[@]}"
  sim_pid=${pids[0]}
else
  if [ -n "$bag" ]; then
    start recorder nice -n "$recorder_nice" "$(node recorder)" --ros-args "${pre[@]}" "${shared[@]}" -p "bag_path:=$bag" "${extra[@]}"
  fi
  # the controller's nodes, as the graph's description lists them (sprbm_control/graph.py); the
  # simulator learns the same list from the allocator
  while read -r name pkg exe own; do
    [ -n "${group_of[$name]:-}" ] && continue      # started with its group below
    own_args=()
    for kv in $own; do own_args+=(-p "$kv"); done
    start "$name" "$(node "$exe" "$pkg")" --ros-args "${pre[@]}" -r "__node:=$name" "${shared[@]}" "${own_args[@]}" "${extra[@]}"
  done <<< "$graph"
  # the simulator's own values from this script's options, in a file read after the others: a
  # file's per-node section outranks a plain -p whatever the order, a later file's the same section
  simfile="$logdir/simulator.params.yaml"
  printf '/**/simulator:\n  ros__parameters:\n    command_timeout: %s\n    frame_prefix: "%s"\n' \
    "$timeout" "${namespace:+$namespace/}" > "$simfile"
  [ -n "$stats" ] && printf '    stats_file: "%s"\n' "$stats" >> "$simfile"
  [ -n "$history" ] && printf '    history_file: "%s"\n' "$history" >> "$simfile"
  # the groups, each one process named by its nodes (the simulator's last, as the simulator
  # alone is started last)
  start_group() {
    local simargs=()
    [ "$1" = "$sim_group" ] && simargs=(--params-file "$simfile")
    start "$(tr , + <<< "${groups[$1]}")" "$(node sprbm-graph-composed)" --controller "$controller" ${model:+--model "$model"} \
      --group "${groups[$1]}" --ros-args "${pre[@]}" "${simargs[@]}" "${shared[@]}" "${extra[@]}"
  }
  sim_group=${group_of[simulator]:-}
  for g in "${!groups[@]}"; do
    [ "$g" = "$sim_group" ] || start_group "$g"
  done
  if [ -n "$sim_group" ]; then
    start_group "$sim_group"
  else
    start simulator "$(node simulator)" --ros-args "${pre[@]}" --params-file "$simfile" "${shared[@]}" "${extra[@]}"
  fi
  sim_pid=${pids[${#pids[@]}-1]}
fi
echo "start_graph.sh: ${#pids[@]} process(es), domain $ROS_DOMAIN_ID${namespace:+, namespace /$namespace}, logs in $logdir"

# Wait for the simulator (the end of the scenario); any other process that dies first is a failure.
# Meanwhile, the simulator's latest progress line (every 5 s of wall time): in place on a
# terminal, one line each otherwise.
simlog="$logdir/${names[${#names[@]}-1]}.log"      # the simulator's process's (composed, a group's)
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
      if [ $respawn = 1 ] && [ "${names[$i]}" != recorder ] && [ "${restarts[$i]}" -lt 5 ]; then
        restarts[$i]=$(( ${restarts[$i]} + 1 ))
        echo "start_graph.sh: ${names[$i]} exited with status $code; started again (${restarts[$i]} of 5)" >&2
        eval "exec ${cmds[$i]}" >> "$logdir/${names[$i]}.log" 2>&1 &
        pids[$i]=$!
        continue
      fi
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
  [ $sim_rc = 0 ] || { echo "start_graph.sh: simulator exited with status $sim_rc" >&2; tail -n 5 "$simlog" >&2 2>/dev/null; rc=1; }
fi
[ -n "$shown" ] && [ -t 1 ] && echo
stop_all
for i in "${!pids[@]}"; do
  [ "${pids[$i]}" = "$sim_pid" ] && continue
  wait "${pids[$i]}" 2>/dev/null; code=$?
  # a node (not the recorder: its bag closes in its teardown) that printed its statistics, so its
  # work was done, and then hung in rclpy's teardown until the SIGKILL: said, not a failed run
  # (docs/faults.md, the finding *A teardown that hangs* under "The table"; its stacks are in its log)
  if [ $code = 137 ] && [ "${killed[$i]:-0}" = 1 ] && [ $rc = 0 ] && [ "${names[$i]}" != recorder ] && \
      grep -q "peak RSS" "$logdir/${names[$i]}.log" 2>/dev/null; then
    echo "start_graph.sh: warning: ${names[$i]} hung in its teardown after its work was done; killed (its log has the stacks)" >&2
    continue
  fi
  if [ $code != 0 ] && [ $code != 130 ]; then
    echo "start_graph.sh: ${names[$i]} exited with status $code" >&2; rc=1
  fi
done
netns_down
trap - EXIT
[ $rc = 0 ] && echo "start_graph.sh: done${bag:+, bag in $bag}"
exit $rc
