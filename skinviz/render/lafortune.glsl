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
const float SKIN_PI = 3.14159265358979;

vec3 skinShade(vec3 N, vec3 L, vec3 V)
{
  float uz = dot(N, L);
  vec3 c = skinIAmbient * skinAmbient;
  if (uz > 0.0)
  {
    float uzvz = uz * dot(N, V);
    float uxyvxy = dot(L, V) - uzvz;
    vec3 f = skinDiffuse * (1.0 / SKIN_PI);
    // @SKIN_LAFORTUNE_LOBES@
    c += skinILight * skinLightScale * f * uz;
  }
  return c;
}
