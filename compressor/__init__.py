"""mitsuba-btf compressor: measured BTF -> resampled tensor -> MLVQ codebooks -> .mlvq.

The offline side of the project.  What it shares with the plugin (the
parameterization, the colour model, the codebook structure, the file formats)
lives in :mod:`btfcore`; importing this package imports nothing else, and
nothing here imports OpenCL or Mitsuba until a stage that needs it runs.
"""
__version__ = "0.1.0"
