import sys

from doomfleet.cli import main

sys.exit(main(["learner", *sys.argv[1:]]))
