"""``flexjax identify``: the plant and the wall fitted to logged traces (command.py), its
figures (figures.py) and the recovery study over seeds (study.py)."""
