"""The dashboard's Lab panel (issue 15): a guided lab's steps, questions and progress."""
