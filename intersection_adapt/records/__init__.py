"""What lands on disk and is read back: run summaries and base records with their schema,
curves (``curve.csv`` and what it says) and the one figure set-up. The lowest layer but the
foundation modules: training writes these, studies and the analysis read them, and nothing
here simulates or trains."""
