"""The episode loop: its records and timeline, the one step function run two ways (engine), the episode
and its runner, the running summary, batches.
"""
