"""Everything that touches a file format: readers, decoding, synchronisation, writers."""
