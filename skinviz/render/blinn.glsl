// Blinn's lighting with the skin material: Bando (2001) eq. 4.12-4.14 and sec. 5.3.
// NumPy reference: skinviz.shading.shade_blinn.
//
//   c = I_ambient r_ambient + I_light r_diffuse cos(theta) + I_light r_specular cos^n(gamma)
//   cos(theta) = max(0, L.N), cos(gamma) = max(0, H.N), H = (L+V)/|L+V|,
//   no specular term where L.N <= 0. With a spread of normals sigma^2 = skinSlopeVar
//   (prefiltered maps), n becomes n' = n / (1 + n sigma^2) and the term is scaled by (n'+1)/(n+1);
//   the diffuse term is that of the mean normal, |n| = 1 / (1 + sigma^2) times that of its direction.
//
// Uniforms (set by skinviz.render.actors, declared by VTK):
//   vec3 skinAmbient (r_ambient = r_diffuse, eq. 5.7), vec3 skinDiffuse (r_diffuse),
//   float skinSpecular (r_specular), float skinShininess (n),
//   float skinIAmbient (0.3), float skinILight (0.7).
vec3 skinShade(vec3 N, vec3 L, vec3 V)
{
  float cosTheta = dot(L, N);
  vec3 h = L + V;
  float hh = dot(h, h);
  float cosGamma = hh > 0.0 ? max(dot(h, N), 0.0) * inversesqrt(hh) : 0.0;
  float spec = 0.0;
  if (cosTheta > 0.0 && cosGamma > 0.0)
  {
    // Toksvig: n' = n / (1 + n sigma^2), scaled by (n' + 1) / (n + 1) to keep the lobe's energy
    float n = skinShininess / (1.0 + skinShininess * skinSlopeVar);
    spec = pow(cosGamma, n) * (n + 1.0) / (skinShininess + 1.0);
  }
  return skinIAmbient * skinAmbient
    + skinILight * (skinDiffuse * (max(cosTheta, 0.0) / (1.0 + skinSlopeVar)) + vec3(skinSpecular * spec));
}
