"""The fractional operators D^alpha inside the scan: the interface, Grunwald-Letnikov over a
fixed history, its sum-of-exponentials form, Oustaloup's filter and the registry
``Config.fractional`` names."""
