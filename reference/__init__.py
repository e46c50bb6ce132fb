"""Mitsuba 3 references: scene export and reference renders (DESIGN §7)."""
