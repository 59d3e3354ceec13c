#!/usr/bin/env bash
# Opens a histnav Foxglove export in Foxglove Studio 1.48 — the last open-source Studio
# (MPL-2.0), whose core Lichtblick forked — headless in Debian's chromium, and checks what
# a user would see: the export loads, the Data source panel shows its topics and a start
# time at the recording's time (not 1970), and the Image panel draws the camera.
#
# Needs node (18 or later) and chromium; fetches four packages from the npm registry,
# each checked against its published sha512: @foxglove/studio-base 1.48.0 (its
# assets/index.js is Studio's web bundle), React 17 that bundle expects, and ws (a
# WebSocket client for the DevTools protocol). Lichtblick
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
command -v node >/dev/null || { echo "needs node 18 or later (apt-get install nodejs)" >&2; exit 2; }
chrome="$(command -v chromium || command -v chromium-browser || true)"
[ -n "$chrome" ] || { echo "needs chromium (apt-get install chromium)" >&2; exit 2; }

work=target/foxglove-studio
www="$work/www"
mkdir -p "$work/npm" "$www"
# A package from the registry, refused unless it has the sha512 npm publishes for it.
fetch() { # name version integrity
  local tgz="$work/npm/$1-$2.tgz" dir="$work/npm/$1"
  if [ ! -d "$dir/package" ]; then
    python3 - "https://registry.npmjs.org/$3" "$4" "$tgz" <<'PY'
import base64, hashlib, sys, urllib.request
url, integrity, out = sys.argv[1:]
data = urllib.request.urlopen(url, timeout=120).read()
got = "sha512-" + base64.b64encode(hashlib.sha512(data).digest()).decode()
if got != integrity:
    sys.exit(f"{url}: sha512 {got} is not the published {integrity}")
open(out, "wb").write(data)
PY
    mkdir -p "$dir" && tar xzf "$tgz" -C "$dir"
  fi
}
fetch studio-base 1.48.0 @foxglove/studio-base/-/studio-base-1.48.0.tgz \
  sha512-EY8cYoHUm6VyTSVZBdfn5EJK2bRwTfAjH92H5wgAEcnKyeCUyKkxjgwbqO2jKwRJGa+7VPaEHHF167BzFh+N4A==
fetch react 17.0.2 react/-/react-17.0.2.tgz \
  sha512-gnhPt75i/dq/z3/6q/0asP78D0u592D5L1pd7M8P+dck6Fu/jJeL6iVVK23fptSUZj8Vjf++7wXA8UNclGQcbA==
fetch react-dom 17.0.2 react-dom/-/react-dom-17.0.2.tgz \
  sha512-s4h96KtLDUQlsENhMn1ar8t2bEa+q/YAtj8pPPdIjPDGBDIVNsrD9aXNWqspUe6AzKCIG0C1HZZLqLV7qpOBGA==
fetch ws 8.18.0 ws/-/ws-8.18.0.tgz \
  sha512-8VbfWfHLbbwu3+N6OKsOMpBdT4kXPDDB9cJk2bJ6mh9ucxdlnNvH1e+roYkKmN9Nxw2yjz7VzeO9oOz2zJ04Pw==
[ -f "$www/assets/index.js" ] || cp -r "$work/npm/studio-base/package/assets" "$www/"
cp "$work/npm/react/package/umd/react.production.min.js" "$work/npm/react-dom/package/umd/react-dom.production.min.js" "$www/"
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
