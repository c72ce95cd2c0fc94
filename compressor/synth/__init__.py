"""Rendered BTF materials: periodic micro-geometry (:mod:`.geometry`), the eleven named
materials and their calibration / held-out split (:mod:`.materials`), the Mitsuba measurement (:mod:`.capture`) and contact
sheets (:mod:`.contact`)."""
