"""The simulated world: the paper's airframe (Eq. 17), its truth, wind and the truth side channel."""
