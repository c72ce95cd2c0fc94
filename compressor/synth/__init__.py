"""Rendered BTF materials: periodic micro-geometry (:mod:`.geometry`), the six named
materials (:mod:`.materials`), the Mitsuba measurement (:mod:`.render`) and contact
sheets (:mod:`.contact`)."""
