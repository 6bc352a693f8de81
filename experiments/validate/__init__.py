"""Validation: our env ports against their references (QuadX twin vs PyFlyt, native vs MJX physics)."""
