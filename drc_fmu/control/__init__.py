"""Control: motion laws, the DRC law and its gain design."""
