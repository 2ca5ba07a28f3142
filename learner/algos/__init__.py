"""The algorithms wing: what learns. `registry.py` lists the algorithms by name; `base.py`
holds the record every algorithm fills in and the roles its trainer plays; `optim.py` the
optimiser pieces they share; one folder per algorithm (`dqn/`, `a3c/`) holds its losses, its
assembler (admitted chunks into what it trains on) and its trainer."""
