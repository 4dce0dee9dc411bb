// "Height field" display mode (Bando 2001 sec. 5.1 (3)): the mesh textured with the height field
// h in [0, 1] (1 = skin surface, furrows lower), unlit. The furrows' depth 1 - h is stretched over
// the field's own range (skinHeightLow = its lowest value) and drawn from cream (skin) to deep blue
// (the deepest furrow), so that furrows 0.1 deep read as clearly as the thesis's 0.25.
// Replaces the Light::Impl tag of VTK's polydata fragment shader. heightmap is a one-channel float texture.
  float skinH = clamp(texture(heightmap, tcoordVCVSOutput).r, 0.0, 1.0);
  float skinT = clamp((1.0 - skinH) / max(1.0 - skinHeightLow, 1e-6), 0.0, 1.0);
  fragOutput0 = vec4(mix(skinHeightSkin, skinHeightDeep, skinT), opacity);
