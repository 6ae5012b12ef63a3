"""Studies over many episodes: validation, the paper's claims and their figures, sweeps, the benchmark,
comparisons, worker pools.
"""

# --figures of validate (both suites) and api.validate: whose figures a study draws
FIGURES = ("none", "failed", "all")
