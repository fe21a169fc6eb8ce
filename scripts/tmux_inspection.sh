#!/usr/bin/env bash
# A complete inspection by key presses, in a real terminal: a fresh `make run` in tmux at 80x24, the default
# scenario from the picker, the vehicle identified, the front axle weighed, the tractor rear group tilted with
# an E-STOP in the middle (acknowledged, the deck lowered in recovery, tilted again), a drive fault injected
# from the Training screen and reset (F11) once its cause is cleared, the trailer tilted, the entries typed with
# one wrong entry (a missing axle rating) corrected, the result and the printed ticket. The screens are saved
# to $OUT (default: a temporary folder) as NN-name.txt and printed.
#
# Environment: TIME_SCALE (default 5: simulated data time per wall time), OUT (captures folder), KEEP=1 keeps
# the work folder (log, tickets). Exit 0: ticket printed; 1: a screen was not seen (it is printed); 77: no tmux.
set -euo pipefail

command -v tmux >/dev/null 2>&1 || { echo "tmux_inspection: tmux is not installed" >&2; exit 77; }
root=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
out=${OUT:-$work/captures}
mkdir -p "$out"
scale=${TIME_SCALE:-5}
sock="tiltdeck-inspection-$$"
tm() { tmux -L "$sock" "$@"; }
cleanup() {
  tm kill-server >/dev/null 2>&1 || true
  if [[ "${KEEP:-0}" != 1 ]]; then rm -rf "$work/log.sqlite"* "$work/tickets" "$work/data"; fi
}
trap cleanup EXIT

# a fresh `make run`: its log, tickets and PIN file go to the work folder, not the checkout
tm -f /dev/null new-session -d -s console -x 80 -y 24 \
  "cd '$root' && TERM=linux TILTDECK_DATA_DIR='$work/data' make -s run DB='$work/log.sqlite' \
     RUN_ARGS='--ticket-dir $work/tickets --time-scale $scale'; echo CONSOLE-EXIT=\$?; sleep 120"

n=0
capture() { tm capture-pane -p -t console; }
snap() {  # snap NAME: save and print the screen
  n=$((n + 1))
  local f
  f=$(printf '%s/%02d-%s.txt' "$out" "$n" "$1")
  capture >"$f"
  echo "--- $1"
  cat "$f"
}
see() {  # see TEXT TIMEOUT_S: wait until TEXT is on the screen
  local deadline=$((SECONDS + $2))
  while ((SECONDS < deadline)); do
    if capture | grep -qF -- "$1"; then return 0; fi
    sleep 0.2
  done
  echo "tmux_inspection: did not see '$1' within $2 s; the screen was:" >&2
  capture >&2
  exit 1
}
# a short pause after each key group: a key that moves the focus (Tab) is handled before the next text arrives
key() { tm send-keys -t console "$@"; sleep 0.3; }
type_text() { tm send-keys -t console -l -- "$1"; sleep 0.3; }
press_until() {  # press_until KEY TEXT TIMEOUT_S: press KEY again until TEXT shows (a step not ready yet)
  local deadline=$((SECONDS + $3))
  while ((SECONDS < deadline)); do
    key "$1"
    for _ in 1 2 3 4 5; do
      if capture | grep -qF -- "$2"; then return 0; fi
      sleep 0.2
    done
  done
  see "$2" 1
}
screen_is() { see "$1" 20; sleep 2; }  # a screen shown the first time takes keys once composed and focused

# 1. the first run offers a vehicle: the default scenario
see "which vehicle drives on?" 90
snap scenario-picker
key Enter
see "Press v to identify" 90
snap deck-idle

# 2. identify: plate, class (general), operator
key v
screen_is "Tractor plate"
type_text "ab 123 c"
see "Tractor plate         ab 123 c " 10
key Tab
key Tab
type_text "ann"
see "Operator              ann" 10
key C-s
see "(approach)" 30
snap deck-approach

# 3. the front axle: drive on, weigh at standstill
key g
see "(ready)" 120
press_until F2 "(weighed)" 60
snap front-weighed
key F5
see "(approach)" 20

# 4. the tractor rear group: tilt, E-STOP on the way up, acknowledge, recovery lowering, tilt again
key g
see "(ready)" 120
press_until F3 "(tilting)" 60
see "TILT  1." 120
key F12
see "(tripped)" 20
snap estop-tripped
key F9
see "(recovery)" 20
snap estop-recovery
key F10
see "(recovery lowering)" 20
see "(ready)" 240
press_until F3 "(tilting)" 60
see "(tilted)" 600
snap tractor-tilted

# 5. a drive fault (instructor: Training screen), its cause cleared, reset with F11, acknowledged with F9
key t
screen_is "Training"
key Home Down Down Down Down Down  # the sixth fault: drive_fault @ drive
key Enter
see "active faults: drive_fault@drive" 20
key x
see "all injected faults cleared" 20
key d
see "F11 Reset" 30
snap drive-fault
key F11
see "drive fault reset done" 30
key F9
see "(ready)" 60
snap drive-fault-reset
key F5
see "(approach)" 20

# 6. the trailer group
key g
see "(ready)" 120
press_until F3 "(tilting)" 60
see "(tilted)" 600
key F5
see "Entries: ctrl+s submits" 60  # the console switches to the Vehicle screen for the entries
screen_is "Operator entries"

# 7. the entries (the focus starts on the first tyre), with the trailer's axle rating forgotten: refused beside
# the field, then corrected. Each field is checked on the screen before the next.
type_text "295/75R22.5"
see "Tyre front axle       295/75R22.5" 10
key Tab
type_text "295/75R22.5"
see "Tyre tractor rear     295/75R22.5" 10
key Tab
type_text "295/75R22.5"
see "Tyre trailer          295/75R22.5" 10
key Tab
key Enter
type_text "neway"
key Enter
see "Suspension tractor    neway-air" 10
key Tab
type_text "0.85"
see "Spring sp. tractor m  0.85" 10
key Tab
type_text "9071.85"
see "Rating tractor kg     9071.85" 10
key Tab
key Tab
key Enter
type_text "4-spring"
key Enter
see "Suspension trailer    4-spring" 10
key Tab
type_text "1.00"
see "Spring sp. trailer m  1.00" 10
key Tab
key Tab
key Tab
type_text "5443"
see "  5443  " 10
key C-s
see "required for a listed" 20
snap entries-refused
type_text "9071.85"  # the refused field has the focus
see "Rating trailer kg     9071.85" 10
key C-s
see "Result  (p print" 400
see "ticket:" 60
snap result

# 7b. the tilt plots: scroll down to the first group's plot, tab to the next group's
press_until Down "tilt fit tractor_rear" 30
for _ in $(seq 14); do key Down; done
see "up points" 20
snap tilt-plot-tractor-rear
key Tab
see "tilt fit trailer" 20
snap tilt-plot-trailer

# 8. the ticket printed again (p) and the console left (no inspection under way: no question)
key p
see "ticket printed" 60
ticket=$(ls "$work"/tickets/ticket-[0-9][0-9][0-9][0-9][0-9][0-9].txt | head -1)  # the original, not the reprint
echo "--- ticket $ticket"
cat "$ticket"
cp "$ticket" "$out/ticket.txt"
key C-q
see "CONSOLE-EXIT=0" 60
echo "tmux_inspection: ok (a complete inspection by key presses, E-STOP and drive fault recovered, ticket printed)"
