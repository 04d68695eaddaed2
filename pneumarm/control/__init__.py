"""Stage 4, controllers.

The protocol they implement, the registry that finds them, gain design and step-response metrics.
"""
