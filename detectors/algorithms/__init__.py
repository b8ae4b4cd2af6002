"""The numpy core: slip detectors, motion monitor, grasp controllers and their parameters.

Pure functions on arrays with streaming twins; nothing here knows where samples come from.
"""
