#!/usr/bin/env bash
# Opens a histnav Foxglove export in Foxglove Studio 1.48 — the last open-source Studio
# (MPL-2.0), whose core Lichtblick forked — headless in Debian's chromium, and checks what
# a user would see: the export loads, the Data source panel shows its topics and a start
# time at the recording's time (not 1970), and the Image panel draws the camera.
#
# Needs node/npm (packages from the npm registry: @foxglove/studio-base 1.48.0, whose
# assets/index.js is Studio's web bundle, and React 17 it expects) and chromium. Lichtblick
# itself is not on npm as an app (only @lichtblick/suite, its extension API types), so it
# cannot be installed here; Studio 1.48 reads MCAP and the foxglove.* schemas the same way.
#
#   scripts/foxglove-studio-check.sh [TRACE]   (default traces/builtin-2024-0005.full.mcap)
# Writes target/foxglove-studio/{shot.png,page.txt}; exit 0 when every check holds.
set -euo pipefail
cd "$(dirname "$0")/.."
trace="${1:-traces/builtin-2024-0005.full.mcap}"
histnav="${HISTNAV:-target/debug/histnav}"
[ -x "$histnav" ] || { echo "no histnav at $histnav: build it (cargo build) or set HISTNAV" >&2; exit 2; }
command -v npm >/dev/null || { echo "needs npm (apt-get install npm)" >&2; exit 2; }
chrome="$(command -v chromium || command -v chromium-browser || true)"
[ -n "$chrome" ] || { echo "needs chromium (apt-get install chromium)" >&2; exit 2; }

work=target/foxglove-studio
www="$work/www"
mkdir -p "$work/npm" "$www"
if [ ! -f "$www/assets/index.js" ]; then
  (cd "$work/npm" && npm pack --silent @foxglove/studio-base@1.48.0 react@17.0.2 react-dom@17.0.2 >/dev/null)
  for p in "$work"/npm/*.tgz; do mkdir -p "${p%.tgz}" && tar xzf "$p" -C "${p%.tgz}"; done
  cp -r "$work"/npm/foxglove-studio-base-1.48.0/package/assets "$www/"
  cp "$work"/npm/react-17.0.2/package/umd/react.production.min.js "$work"/npm/react-dom-17.0.2/package/umd/react-dom.production.min.js "$www/"
fi
cp scripts/foxglove-studio/index.html scripts/foxglove-studio/serve.js "$www/"
rm -f "$www"/*.foxglove.mcap
"$histnav" export foxglove "$trace" --out "$www"
export_file="$(basename "$(ls "$www"/*.foxglove.mcap)")"

port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
node "$www/serve.js" "$port" &
server=$!
trap 'kill $server 2>/dev/null || true' EXIT
sleep 1
url="http://127.0.0.1:$port/index.html?ds=remote-file&ds.url=http://127.0.0.1:$port/$export_file"
if [ ! -f "$work/npm/ws/package/index.js" ]; then
  (cd "$work/npm" && npm pack --silent ws@8.18.0 >/dev/null && mkdir -p ws && tar xzf ws-8.18.0.tgz -C ws)
fi
cp scripts/foxglove-studio/drive.js "$www/"
dport=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
rm -rf "$work/profile"
"$chrome" --headless --no-sandbox --disable-dev-shm-usage --no-first-run --window-size=1400,900 \
  --use-gl=angle --use-angle=swiftshader --enable-unsafe-swiftshader \
  --remote-debugging-port="$dport" --user-data-dir="$work/profile" "$url" 2>/dev/null &
browser=$!
trap 'kill $server $browser 2>/dev/null || true' EXIT
WS_MODULE="$PWD/$work/npm/ws/package" node "$www/drive.js" "$dport" /camera/rgb 120 "$work/page.txt" "$work/shot.png"
kill $browser 2>/dev/null || true

fail=0
check() { if grep -q -- "$2" "$work/page.txt"; then echo "ok    $1"; else echo "FAIL  $1 (no \"$2\" in $work/page.txt)"; fail=1; fi; }
nocheck() { if grep -q -- "$2" "$work/page.txt"; then echo "FAIL  $1 (\"$2\" in $work/page.txt)"; fail=1; else echo "ok    $1"; fi; }
check "Studio loaded the export from the remote-file source" "127.0.0.1:$port"
check "the topics list shows the camera as foxglove.CompressedImage" "foxglove.CompressedImage"
check "the topics list shows the calibration" "/camera/calibration"
check "the topics list shows the VLM log" "foxglove.Log"
nocheck "the start time is the recording's, not 1970" "^0\.000000000"
check "the start time is a date" "^20[0-9][0-9]-"
nocheck "the Image panel is not waiting for images" "Waiting for images"
nocheck "the harness saw no error" "^harness: \|^error: "
if grep -q "No problems found" "$work/page.problems.txt"; then echo "ok    Studio lists no problems with the export"
else echo "FAIL  Studio lists problems with the export:"; grep -A3 "^Problems" "$work/page.problems.txt" | sed 's/^/      /'; fail=1; fi
echo "screenshot: $work/shot.png"
exit $fail
