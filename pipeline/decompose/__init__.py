"""Stage 4 — decompose: ideal/ (untouched regions rebuilt as exact primitives) and sheets
(the medial surface split into sheets and struts); stage runs both."""
