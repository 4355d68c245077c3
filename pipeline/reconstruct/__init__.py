"""Stage 5 — reconstruct: stage (strategy dispatch), contract (ReconstructInputs →
StrategyResult), gates (the Judge), faceted, analytical/, polygonal/, thicken (variants)."""
