// BRDF1: a Lafortune BRDF (Bando 2001 eq. 4.15, 4.16), by default the fit of the skin measured by
// Marschner et al. (1999) in data/brdf. NumPy reference: skinviz.shading.shade_lafortune.
//
//   f_r(u, v) = D/pi + sum_i max(0, Cxy_i (u.v - u_z v_z) + Cz_i u_z v_z)^n_i   (pbrt convention)
//   c = I_ambient D + I_light * lightScale * f_r(L, V) * max(0, N.L)
//
// with u = L, v = V and z = N (isotropic lobes need no tangent frame).
// Uniforms: vec3 skinAmbient (= D), vec3 skinDiffuse (D), float skinIAmbient, float skinILight,
//   float skinLightScale (pi), int lafLobes, float lafCxy[3*SKIN_MAX_LOBES], lafCz[...], lafN[...]
//   (lobe i, channel j at index 3*i + j).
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
    for (int i = 0; i < lafLobes; ++i)
    {
      vec3 cxy = vec3(lafCxy[3 * i], lafCxy[3 * i + 1], lafCxy[3 * i + 2]);
      vec3 cz = vec3(lafCz[3 * i], lafCz[3 * i + 1], lafCz[3 * i + 2]);
      vec3 n = vec3(lafN[3 * i], lafN[3 * i + 1], lafN[3 * i + 2]);
      vec3 b = cxy * uxyvxy + cz * uzvz;
      vec3 p = pow(max(b, vec3(1e-30)), n);
      f += mix(vec3(0.0), p, greaterThan(b, vec3(0.0)));
    }
    c += skinILight * skinLightScale * f * uz;
  }
  return c;
}
