"""doomfleet: distributed deep RL from raw pixels in ViZDoom."""
__version__ = "0.1.0"
