// BRDF2: Lambert diffuse + Kelemen/Szirmay-Kalos specular with the skin parameters of d'Eon and
// Luebke, GPU Gems 3 ch. 14 (F0 0.028, Beckmann m 0.3, rho_s 0.18). A published model, not a
// measurement. NumPy reference: skinviz.shading.shade_kelemen.
//
//   pi f_r = albedo + rho_s P_H(N.H) F(V.H) / |L+V|^2
//   P_H = exp(-tan^2(a)/m^2) / (m^2 cos^4(a)),  F = (1-V.H)^5 + F0 (1 - (1-V.H)^5)
//   c = I_ambient albedo + I_light (pi f_r) max(0, N.L)
//
// Uniforms: vec3 skinAmbient (= albedo), vec3 skinDiffuse (albedo), float skinIAmbient,
//   float skinILight, float ksF0, float ksRoughness, float ksRhoS.
vec3 skinShade(vec3 N, vec3 L, vec3 V)
{
  float cosTheta = dot(N, L);
  vec3 c = skinIAmbient * skinAmbient;
  if (cosTheta > 0.0)
  {
    vec3 h = L + V;
    float hh = dot(h, h);
    float spec = 0.0;
    if (hh > 0.0)
    {
      vec3 H = h * inversesqrt(hh);
      float ndoth = dot(N, H);
      if (ndoth > 0.0)
      {
        float c2 = ndoth * ndoth;
        float m2 = ksRoughness * ksRoughness + skinSlopeVar;  // widened by the normals' spread
        float ph = exp(-((1.0 - c2) / c2) / m2) / (m2 * c2 * c2);
        float base = clamp(1.0 - dot(V, H), 0.0, 1.0);
        float b2 = base * base;
        float e = b2 * b2 * base;
        float F = e + ksF0 * (1.0 - e);
        spec = max(ph * F / hh, 0.0);
      }
    }
    // the diffuse term of the mean normal (length 1 / (1 + sigma^2)): Lambert is linear in N
    c += skinILight * (skinDiffuse / (1.0 + skinSlopeVar) + vec3(ksRhoS * spec)) * cosTheta;
  }
  return c;
}
