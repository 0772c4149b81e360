# The elevation the user gives (View.elevation; --ref-elevation / --query-elevation): nothing is
# estimated. A reference without one is an error; a query without one gets the grid's fixed scan.
_target_: gen2sm.elevation.GivenElevation
elevation: null        # a fixed elevation (degrees) for every image that has none
