"""Stage 7 — verify: report (report.json), extras (stiffness check, thickness), preview_check
(the GLB check), stiffness (linear elasticity), report_html."""
