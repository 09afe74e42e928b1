# A GA slow enough (about 0.3 s a seed) that a test can interrupt a sweep in the middle.
ga:
  generations: 300
demos:
  chunk_size: 2
benchmark:
  chunk_size: 2
