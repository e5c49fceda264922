// The one rule for "is there geometry at this pixel", shared by every pass (network and
// classical): a finite view depth >= FLT_MIN. Zero, negative, NaN, Inf and denormal depths
// are background (many GPUs flush denormals to zero, so treating them as background is the
// only rule every driver agrees on). The PyTorch and numpy references use the same rule.

bool finite1(float v) { return !(isnan(v) || isinf(v)); }

bool is_geometry(float d) { return d >= 1.17549435e-38 && finite1(d); }
