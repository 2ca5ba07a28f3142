import sys

from doomfleet.cli import main

sys.exit(main())
