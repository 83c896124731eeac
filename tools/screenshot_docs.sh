#!/usr/bin/env bash
# Screenshots of a few pages of the built docs site (site/, from `make docs`) in headless Chromium, to check
# that they render: env pages generated from docstrings, the API reference, a results page.
#
#   bash tools/screenshot_docs.sh [OUTPUT_DIR]      # default build/docs-screenshots
#
# Needs a Chromium binary (Debian: `apt-get install chromium`).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-$root/build/docs-screenshots}"
browser="$(command -v chromium || command -v chromium-browser || command -v google-chrome || true)"
if [ -z "$browser" ]; then
    echo "no Chromium found (apt-get install chromium)" >&2
    exit 1
fi
if [ ! -f "$root/site/index.html" ]; then
    echo "site/ is not built: run make docs first" >&2
    exit 1
fi
mkdir -p "$out"
for page in index envs/crowd_nav envs/construction_site api results/crowd-policy guide/crowd; do
    file="$root/site/$page/index.html"
    [ "$page" = index ] && file="$root/site/index.html"
    png="$out/$(echo "$page" | tr / _).png"
    "$browser" --headless --no-sandbox --disable-gpu --hide-scrollbars --window-size=1280,1600 \
        --screenshot="$png" "file://$file" > /dev/null 2>&1
    echo "$png"
done
