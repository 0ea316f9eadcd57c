"""Controllers of Ch. 3 (PF1, PF2), timing laws and the linear laws (3.22)."""
