"""Multiple-timescale recurrent neural network (MTRNN) of Tatsch et al., section 3, trained by hand-written BPTT."""
