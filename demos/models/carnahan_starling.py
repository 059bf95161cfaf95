"""The Carnahan-Starling radial distribution function, rescaled to the packing limit nu0.

Carnahan & Starling (1969) give g0 = (1 - nu/2)/(1 - nu)^3 for hard spheres, which stays finite
up to nu = 1.  Written in nu/nu0 it diverges at the packing limit nu0 (like nu0^3/(nu0 - nu)^3,
faster than the paper's 1/(1 - (nu/nu0)^(1/3)) ~ 3 nu0/(nu0 - nu)), and every closure built on
g0 (f1, f2, f3, f5, the bulk viscosity, the wall laws) follows.  A granflow model file
(docs/model.md, "A model of your own").
"""

NAME = "carnahan-starling"


def g0(nu, nu0):
    x = nu / nu0
    return (1.0 - 0.5 * x) / (1.0 - x) ** 3
