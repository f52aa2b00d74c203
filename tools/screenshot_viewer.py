"""Screenshot the dashboard (served Rerun web viewer in headless Chromium) to docs/img/dashboard.png.

Usage (by hand; needs ``apt-get install -y chromium``; takes about a minute)::

    XDG_CONFIG_HOME=$PWD/.config .venv/bin/python tools/screenshot_viewer.py [run.rrd] [--wait-s 40]

See dashboards/screenshot.py and docs/dashboards.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dashboards.screenshot import main  # noqa: E402

if __name__ == "__main__":
    main()
