# The nest server's test needs: a real headless Chromium for the dashboard test (Debian's
# chromium, driven by the playwright Python package; `playwright install` is never run).
if [ "$PURPOSE" = test ]; then
  apt_install chromium || echo "setup: chromium not installed: the dashboard browser test will be skipped" >&2
fi
