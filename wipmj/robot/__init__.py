"""The robot and its signals: parameters from the MJCF, the analytic models, the plants, sensors,
estimator, faults, mixer.
"""
