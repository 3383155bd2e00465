"""The collocation NLP, its solve, the landing re-timing, validation, the pipeline of one operating point."""
