"""The paper's figures: design (Figs. 13-17), identification (Figs. 9, 11), experiments
(Figs. 19-22) and the robustness and intention-frequency sweeps (matplotlib, Agg)."""
