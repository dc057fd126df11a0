"""Reporting: figures, videos and reports, read-only consumers of saved results."""
