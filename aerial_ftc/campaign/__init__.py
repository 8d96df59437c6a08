"""Robustness campaigns: many scenarios varied along axes, run on Dask, tabulated and reported
(``aerial-ftc campaign``; docs/campaigns.md)."""
