"""From an opened log to synchronised frames.

Topic selection, time ranges, approximate-time sync, prefetch, decoding ahead, truth lines.
"""
