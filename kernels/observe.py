"""In-kernel observables, sampled stroboscopically once per drive period (docs/model.md, "What
is read off each layer"). Full fields never need to leave the device.

Columns of one sample (``OBS_NAMES``), with hbar the mean height:

    t         sample time (units tau = sqrt(h0/g))
    amp       max h - min h
    mass      sum_i W_i h_i   (planar: int h dx; radial: int h r dr)
    hmin      min h
    hmax      max h
    d1        rms(h(t) - h(t - T))     large for period-2 motion
    d2        rms(h(t) - h(t - 2T))    small for period-2 (and period-1) steady motion
    extent    size of the excited region {|h - hbar| > threshold}: its length (planar) or the
              radius of the disk of the same area (radial)
    center    centre of the excitation, weighted by (h - hbar)^2 (circular mean if periodic)
    n_regions number of connected excited regions
    vmax      max |v|
"""
OBS_NAMES = ("t", "amp", "mass", "hmin", "hmax", "d1", "d2", "extent", "center", "n_regions", "vmax")
NOBS = len(OBS_NAMES)
OBS = {name: k for k, name in enumerate(OBS_NAMES)}
