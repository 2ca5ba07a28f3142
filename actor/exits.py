"""The exit codes an actor worker reports to its supervisor (actor/supervisor.py), here so that
the supervisor reads them without importing the worker (torch, ViZDoom): it only starts workers."""

CONFIG_EXIT = 2  # the learner's settings do not fit this actor: restarting will not help
NEW_RUN_EXIT = 3  # the learner now runs another run: exit so the supervisor starts us afresh
WEDGED_EXIT = 4  # the game library stayed blocked after its engine was killed
