"""The page's plumbing shared by every tab: layout for small windows, network logs, the recompute thread."""
