"""The paper job: the paper's numbers (numbers), the report (report), its figures (figures) and
the job itself (job.run_paper)."""
