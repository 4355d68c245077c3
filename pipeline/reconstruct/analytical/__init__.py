"""The analytical strategy (seed paper strategy 1, automated): thickened B-spline sheets.

:func:`pipeline.reconstruct.analytical.build.analytical` is the strategy; ``sheet`` builds
a thickened sheet, ``strut`` a variable-radius sweep.
"""
