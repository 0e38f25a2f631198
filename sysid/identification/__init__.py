"""Identification: block-Hankel factor, subspace step, B/D/x0, order selection, N4SID, the model artifact."""
