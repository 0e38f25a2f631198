"""Certification: geofences, Lyapunov synthesis (cvxpy), checked certificates, families, moving obstacles."""
