"""report room of hybriddesign: the plotting style and the study report (Markdown, HTML); see docs/architecture.md."""
