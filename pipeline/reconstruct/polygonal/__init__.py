"""The polygonal reconstruction strategy (seed paper strategy 2, automated).

:func:`pipeline.reconstruct.polygonal.build.polygonal` is the strategy (see that module);
``quadmesh`` (quad layouts), ``layout``, ``subdivide`` and ``project`` are its steps; the
B-spline patches and their sewing are :mod:`pipeline.kernels.bspline`.
"""
