"""Figures and identification reports (HTML and PDF). The only stage that imports matplotlib."""
