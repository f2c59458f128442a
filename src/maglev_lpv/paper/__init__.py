"""The paper job: the paper's numbers (numbers), what our runs say about them (findings), the
report (report, tables), its figures (figures) and the job itself (job.run_paper)."""
