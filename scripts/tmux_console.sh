#!/usr/bin/env bash
# Drive `station console --sim` in a real terminal: tmux at 80x24, send-keys and capture-pane.
# Checks that the console renders (deck screen, e-stop key visible), accepts keys (help overlay, the vehicle
# screen, typing into a field, back to the deck) and quits cleanly with ctrl+q. Prints the captured screens.
# Exit 0: all seen; 1: something was not seen (the pane is printed); 77: tmux is not installed.
set -euo pipefail

command -v tmux >/dev/null 2>&1 || { echo "tmux_console: tmux is not installed" >&2; exit 77; }
root=$(cd "$(dirname "$0")/.." && pwd)
station=${STATION:-$root/.venv/bin/station}
work=$(mktemp -d)
sock="tiltdeck-console-$$"
tm() { tmux -L "$sock" "$@"; }
cleanup() { tm kill-server >/dev/null 2>&1 || true; rm -rf "$work"; }
trap cleanup EXIT

# TERM=linux: the plain Linux text console's terminal type (few glyphs, 8 colours)
tm -f /dev/null new-session -d -s console -x 80 -y 24 \
  "cd '$work' && TERM=linux '$station' console --sim --db '$work/log.sqlite' --ticket-dir '$work/tickets'; \
   echo CONSOLE-EXIT=\$?; sleep 60"

capture() { tm capture-pane -p -t console; }

see() {  # see TEXT TIMEOUT_S: wait until TEXT is on the screen
  local deadline=$((SECONDS + $2))
  while ((SECONDS < deadline)); do
    if capture | grep -qF -- "$1"; then return 0; fi
    sleep 0.2
  done
  echo "tmux_console: did not see '$1' within $2 s; the screen was:" >&2
  capture >&2
  exit 1
}

see "which vehicle drives on?" 60  # the simulated deck without --scenario offers the scenarios first
tm send-keys -t console Escape     # keep the empty deck
see "F12 E-STOP" 30
see "Identify" 20
echo "--- deck screen"; capture
tm send-keys -t console F1
see "Help: Deck" 10
tm send-keys -t console Escape
sleep 0.5  # a lone Escape is told from an Alt+key by its timeout
tm send-keys -t console v
see "Tractor plate" 10
tm send-keys -t console T M U X 0 1
see "TMUX01" 10
echo "--- vehicle screen"; capture
tm send-keys -t console F12
sleep 0.5
tm send-keys -t console C-q
see "CONSOLE-EXIT=0" 30
echo "tmux_console: ok (rendered at 80x24, keys accepted, clean exit)"
