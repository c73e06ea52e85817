"""The strawcal command-line interface (click). No computation lives here."""
