"""Result files: CSV tables, summary JSON, per-log plots and the batch comparison report."""
