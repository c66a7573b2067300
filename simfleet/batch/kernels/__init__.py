"""Compiled (numba) kernels of the batch simulator: the law's own elementwise functions gathered over many
fleets (``field``), the network model (``net``) and the integrator (``step``), over the data laid out in
``layout``. Internal to :mod:`simfleet.batch`."""
