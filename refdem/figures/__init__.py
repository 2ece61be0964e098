"""The paper's figures (paper: Figs. 2-15 as sweeps and plots) and plotting helpers."""
