"""Compiled (numba) kernels of the batch simulator: the law's own elementwise functions gathered over many
fleets (``field``), the network model (``net``) and the integrator (``step``). Internal to :mod:`simfleet.batch`."""
