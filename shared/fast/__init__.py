"""Compiled fast path of the offline build (numba); equal to ``shared.core`` by test."""
