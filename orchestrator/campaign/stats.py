"""Statistics, figures and ``campaign_report.md`` of a campaign's table (filled below)."""
