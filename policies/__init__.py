"""Communication selectors for iknap-env."""
