"""Weight importers from other projects' checkpoint layouts onto StreamPI's parameter names."""
