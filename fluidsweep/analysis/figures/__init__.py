"""The thesis' figures 4.3 to 4.9, one module per figure or closely related pair; `common` holds what
they share and says what a figure function takes and returns. analysis/report.py assembles them."""
