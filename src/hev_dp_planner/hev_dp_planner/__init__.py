"""Dynamic-programming energy manager for the two-planetary-gear HEV."""
