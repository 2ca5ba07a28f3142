"""The algorithms wing: what learns. `registry.py` lists the algorithms by name for the learner;
`base.py` holds the record every algorithm fills in and the roles its trainer plays; `optim.py`
the optimiser pieces they share and `optim_config.py` the optimiser settings of their config
sections; `baseline.py` the random-policy baseline. One folder per algorithm (`dqn/`, `a3c/`)
holds all that is its own: what every process of its runs needs (its config section, heads and
acting rule, registered by its `plugin.py`, which actors load as a plugin) and what only the
learner needs (its losses, its assembler of admitted chunks, its trainer, its record in
`algorithm.py`)."""
