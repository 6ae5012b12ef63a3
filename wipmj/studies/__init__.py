"""Studies over many episodes: validation, the paper's claims and their figures, sweeps, the benchmark,
comparisons, worker pools.
"""
