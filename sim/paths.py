"""Where the project's data folders are (robots/, worlds/).

The package is installed editable (`pip install -e .`, as scripts/setup.sh
does), so the data folders are found next to the source tree.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROBOTS_URDF_DIR = ROOT / "robots" / "urdf"
SENSORS_DIR = ROOT / "robots" / "sensors"
WORLDS_DIR = ROOT / "worlds"
