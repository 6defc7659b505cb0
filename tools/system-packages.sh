#!/usr/bin/env bash
# System packages the tests need, installed if missing (Debian or Ubuntu, as root):
#   libpango-1.0-0, libpangoft2-1.0-0  WeasyPrint lays out the PDF report with Pango
#   fonts-dejavu-core                  the report's typeface
#   chromium                           tests/reporting/test_html_browser.py lays out the HTML
# Without root or apt-get it only says what is missing: the browser test then skips, and the
# PDF report (a core feature) fails with the install hint. Part of the README's test command.
set -u
missing=()
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
have_lib libpango-1.0.so.0 || missing+=(libpango-1.0-0)
have_lib libpangoft2-1.0.so.0 || missing+=(libpangoft2-1.0-0)
ls /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf >/dev/null 2>&1 || missing+=(fonts-dejavu-core)
command -v chromium >/dev/null 2>&1 || missing+=(chromium)
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
    export DEBIAN_FRONTEND=noninteractive
    if ! { apt-get update -qq && apt-get install -y -qq --no-install-recommends "${missing[@]}"; } \
        >/tmp/valveid-system-packages.log 2>&1; then
        echo "system-packages: could not install ${missing[*]} (see /tmp/valveid-system-packages.log)" >&2
    fi
else
    echo "system-packages: not installed: ${missing[*]} (needs root and apt-get)" >&2
fi
exit 0
