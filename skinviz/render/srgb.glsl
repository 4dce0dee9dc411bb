// The renderer's output encoding (skinviz.render.colour): the linear shading result, clamped to
// [0, 1], encoded with the IEC 61966-2-1 (sRGB) curve for the display. NumPy reference:
// skinviz.render.colour.display_colour. Compiled without SKIN_SRGB_OUTPUT (output 'linear') it
// only clamps.
// The spread of the normals under the fragment's sample (Toksvig's sigma^2, set by Wrinkles
// mode's body before it shades; 0 elsewhere). The lighting models widen their specular lobe by it.
float skinSlopeVar = 0.0;

vec3 skinDisplay(vec3 c)
{
  c = clamp(c, 0.0, 1.0);
#ifdef SKIN_SRGB_OUTPUT
  vec3 lo = 12.92 * c;
  vec3 hi = 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055;
  c = mix(hi, lo, vec3(lessThanEqual(c, vec3(0.0031308))));
#endif
  return c;
}
