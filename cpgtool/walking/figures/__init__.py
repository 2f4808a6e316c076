"""The walking figures: Figs. 11-15 of a walking run and its ZMP table (:mod:`.run_figures`),
a walker's closed-loop balance and snapshots (:mod:`.closed_loop_figures`)."""
