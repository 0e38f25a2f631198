"""Closed loop: governed scenario flights (static and dynamic geofences) and their plots."""
