#!/usr/bin/env bash
# Render a `replay score` report.html in headless Chromium, offline, and check what it shows.
#
#   scripts/check_report.sh OUT_DIR/report.html [SHOT.png]
#
# Needs Chromium (Debian/Ubuntu: apt-get install -y chromium). All host names are mapped to
# nothing, so the page must render with no network (self-contained). Writes a full-page
# screenshot (default: next to the report) and checks the rendered DOM for the sections and
# the two inline SVG plots. Exit 0 = rendered and complete, 1 = something missing,
# 2 = no browser / bad usage.
set -euo pipefail
REPORT=${1:?usage: scripts/check_report.sh OUT_DIR/report.html [SHOT.png]}
SHOT=${2:-${REPORT%.html}.png}
BROWSER=$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)
if [ -z "$BROWSER" ]; then
  echo "check_report: chromium not found (apt-get install -y chromium)" >&2
  exit 2
fi
URL="file://$(realpath "$REPORT")"
FLAGS=(--headless --no-sandbox --disable-gpu --hide-scrollbars
       --host-resolver-rules="MAP * ~NOTFOUND" --window-size=1200,3000)
"$BROWSER" "${FLAGS[@]}" --screenshot="$SHOT" "$URL" >/dev/null 2>&1
DOM=$("$BROWSER" "${FLAGS[@]}" --dump-dom "$URL" 2>/dev/null)
status=0
for section in "Totals (weighted by scored agents)" "Per class" "Error vs. prediction horizon" \
               "Distribution of per-log minFDE" "Worst" "Failed logs"; do
  if ! grep -qF "$section" <<<"$DOM"; then
    echo "check_report: missing section: $section" >&2
    status=1
  fi
done
n_svg=$(grep -o "<svg" <<<"$DOM" | wc -l)
if [ "$n_svg" -lt 2 ]; then
  echo "check_report: expected 2 inline SVG plots, found $n_svg" >&2
  status=1
fi
[ -s "$SHOT" ] || { echo "check_report: no screenshot written" >&2; status=1; }
[ "$status" -eq 0 ] && echo "check_report: $REPORT rendered offline -> $SHOT ($n_svg SVG plots)"
exit "$status"
