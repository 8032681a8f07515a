"""``python -m plant_sitl`` = ``plant-sitl``."""
import sys

from .cli import main

sys.exit(main())
