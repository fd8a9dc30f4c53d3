"""The paper's evaluation (Sec. IV) reproduced in the synthetic world, with baselines."""
