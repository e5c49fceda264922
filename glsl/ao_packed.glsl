// What a pass that the depth-aware denoise reads writes (the horizon passes GTAO and VBAO, and a
// separable denoise's x pass): AO `ao` at a pixel of geometry depth `d` (0 on background).
// PACK_DEPTH: (ao, d) into an RG target, so the denoise reads each tap's AO and depth in one
// fetch (on a CPU rasteriser a fetch costs more than the few multiply-adds of a tap; the same
// AO bit for bit); else AO alone.
vec4 ao_output(float ao, float d) {
#ifdef PACK_DEPTH
    return vec4(ao, d, 0.0, 0.0);
#else
    return vec4(ao);
#endif
}
