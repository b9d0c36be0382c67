"""``stewart study thesis``: the thesis's section V experiments on both plants, reported."""
