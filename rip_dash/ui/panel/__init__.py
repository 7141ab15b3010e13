"""The left panel: controls and their values, the widgets, what the buttons do, and the Export tab."""
