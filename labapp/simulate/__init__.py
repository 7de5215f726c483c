"""The paper's simulation studies, reproduced in 'paper' and 'physical' mode."""
