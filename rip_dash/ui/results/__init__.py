"""The results panel's Responses, Poles & analysis and Table 1: engine calls, run history, texts and plots."""
