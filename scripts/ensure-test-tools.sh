#!/usr/bin/env bash
# Debian packages the tests use, installed when missing: Chromium for the browser tests
# (Playwright drives it; no `playwright install`) and poppler-utils (pdftotext, pdftoppm,
# pdffonts, pdfinfo) to read and render the PDF reports.
set -euo pipefail
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v pdftotext >/dev/null 2>&1 || missing+=(poppler-utils)
if [ "${#missing[@]}" -eq 0 ]; then
  exit 0
fi
echo "installing Debian packages for the tests: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq "${missing[@]}" >/dev/null
