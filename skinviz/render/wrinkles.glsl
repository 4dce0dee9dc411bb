// "Wrinkles" display mode (Bando 2001 sec. 5.1 (3), 5.3): the shaded wrinkle pattern.
// Replaces the Light::Impl tag of VTK's polydata fragment shader. The normal map holds unit normals in object (model) space as float
// RGB = xyz; it is rotated with the model by VTK's normal matrix (the thesis's M n, sec. 5.3).
// Texels with no normal (zero vectors, outside the mapped mesh), or whose normal faces away from
// the fragment's surface, fall back to the interpolated vertex normal. The light is parallel, skinLightDir in view space (towards the light); the view
// vector is (0,0,1) for a parallel projection and towards the eye otherwise. The colour is
// shaded in linear light and written through skinDisplay (srgb.glsl: sRGB for the display).
  // Alpha is 1 where a texel holds a normal: rgb / alpha is the mean normal of the texels a
  // (mip-)sample covers, and its length below 1 their spread (Toksvig): skinSlopeVar widens the
  // specular lobe of the model (srgb.glsl declares it; 0 for unit normals). Only with the
  // prefilter (SKIN_PREFILTER, mipmapped maps): a bilinear sample is the thesis's one texel.
  vec4 skinT = texture(normalmap, tcoordVCVSOutput);
  vec3 skinNObj = skinT.a > 1e-6 ? skinT.xyz / skinT.a : vec3(0.0);
#ifdef SKIN_PREFILTER
  float skinMean = min(length(skinNObj), 1.0);
  skinSlopeVar = skinMean > 1e-3 ? (1.0 - skinMean) / skinMean : 0.0;
#endif
  vec3 skinN = normalMatrix * skinNObj;
  float skinLen = length(skinN);
  skinN = skinLen > 1e-6 ? skinN / skinLen : normalVCVSOutput;
  // A texel shared by two sides of the surface (palm and back of a hand under a planar
  // projection) holds the normal of the side that won the painter's order: on the other side it
  // faces away from the surface, so that side keeps its smooth vertex normal.
  if (dot(skinN, normalVCVSOutput) < 0.0) skinN = normalVCVSOutput;
  vec3 skinV = cameraParallel != 0 ? vec3(0.0, 0.0, 1.0) : normalize(-vertexVC.xyz);
  fragOutput0 = vec4(skinDisplay(skinShade(skinN, skinLightDir, skinV)), opacity);
