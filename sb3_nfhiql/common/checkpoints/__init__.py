"""Model zips that cannot run code: reading a zip's bytes and plain entries, the plain-data manifest written beside
SB3's entries, and the checks of every value a zip may set on a model, before SB3's loader sets it."""
