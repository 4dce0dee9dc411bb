// BRDF1: a Lafortune BRDF (Bando 2001 eq. 4.15, 4.16), by default the fit of the skin measured by
// Marschner et al. (1999) in data/brdf. NumPy reference: skinviz.shading.shade_lafortune.
//
//   f_r(u, v) = D/pi + sum_i max(0, Cxy_i (u.v - u_z v_z) + Cz_i u_z v_z)^n_i   (pbrt convention)
//   c = I_ambient D + I_light * lightScale * f_r(L, V) * max(0, N.L)
//
// with u = L, v = V and z = N (isotropic lobes need no tangent frame).
// Uniforms: vec3 skinAmbient (= D), vec3 skinDiffuse (D), float skinIAmbient, float skinILight,
//   float skinLightScale (pi), and per lobe i: vec3 lafCxy<i>, lafCz<i>, lafN<i> (RGB).
// The renderer writes one line per lobe i of the loaded BRDF in place of the lobes marker
// comment below (unrolled: llvmpipe runs that faster than a loop over uniform arrays):
//   f += pow(max(lafCxy<i> * uxyvxy + lafCz<i> * uzvz, vec3(0.0)), lafN<i>);
// pow(0, n) is defined (0) for n > 0, which load_lafortune enforces.
//
// Table path (no pow), compiled when SKIN_LAFORTUNE_TABLE is defined. Since
// u.v - u_z v_z = L.V - p with p = (N.L)(N.V), f_r depends on the normal only through the scalar p,
// every lobe's argument being affine in p: Cxy_i L.V + (Cz_i - Cxy_i) p. With a parallel light
// (L is the uniform skinLightDir) and an orthographic camera (V = (0, 0, 1) in view space),
// L.V = skinLightDir.z is the same for every fragment, so f_r(L, V) = F(p) for one function F per
// frame. The renderer tabulates F (the whole f_r, diffuse D/pi included, RGB) on the CPU with the
// NumPy reference maths (skinviz.shading.lafortune_table) at W nodes uniform in p over its full
// range [lafTableP0, lafTableP0 + 1] = [(L.V - 1)/2, (L.V + 1)/2] (uniform in p is uniform in
// every lobe's argument, so the n = 64 lobe is sampled as finely as the broad ones), and
// re-tabulates whenever the light or the BRDF changes (turning the camera does not change L.V:
// both vectors are in view space). Node k sits at the centre of texel k of the W x 1 float texture
// lafTable (clamp to edge, linear filtering), so the lookup is the linear interpolation of the
// nodes: exact up to that interpolation (below 0.05/255 in the colour with 2048 nodes for the skin
// fit, 0.11/255 for a unit n = 64 lobe; llvmpipe's 8-bit filter weights add at most
// |f_r'| / (512 (W - 1)), below 0.06/255 in the colour; rendered, the table and analytic paths
// differ by at most one grey level of rounding, tests/test_render.py).
// Uniforms: float lafTableP0, lafTableScale (= (W - 1) / W), lafTableOffset (= 0.5 / W).
// With a perspective camera V varies per fragment and the renderer compiles the analytic path
// instead (it watches the camera before each frame; each variant compiles once, VTK caches it).
// The two paths are a preprocessor choice rather than a branch on a uniform because llvmpipe
// (Mesa 22) executes both sides of a uniform branch: the table would then save nothing.
const float SKIN_PI = 3.14159265358979;

vec3 skinShade(vec3 N, vec3 L, vec3 V)
{
  float uz = dot(N, L);
  vec3 c = skinIAmbient * skinAmbient;
  if (uz > 0.0)
  {
    float uzvz = uz * dot(N, V);
#ifdef SKIN_LAFORTUNE_TABLE
    float s = clamp(uzvz - lafTableP0, 0.0, 1.0);
    vec3 f = texture(lafTable, vec2(s * lafTableScale + lafTableOffset, 0.5)).rgb;
#else
    float uxyvxy = dot(L, V) - uzvz;
    vec3 f = skinDiffuse * (1.0 / SKIN_PI);
    // @SKIN_LAFORTUNE_LOBES@
#endif
    // prefiltered maps: the diffuse part is that of the mean normal (length 1 / (1 + sigma^2));
    // the lobes are not widened
    f -= skinDiffuse * (1.0 / SKIN_PI) * (skinSlopeVar / (1.0 + skinSlopeVar));
    c += skinILight * skinLightScale * f * uz;
  }
  return c;
}
