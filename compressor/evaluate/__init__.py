"""Compress-then-render evaluation: Table 1, comparison figures, rate-quality plots (``mlvq evaluate``)."""
