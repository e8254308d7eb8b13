"""From observations to parameters: rough identification from single-joint sweeps, the
identifiable set, and the robust fine fit with its covariance."""
