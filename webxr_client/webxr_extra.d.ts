// WebXR Hand Input calls that @types/webxr does not declare (https://immersive-web.github.io/webxr-hand-input/).
interface XRFrame {
  fillPoses?(spaces: Iterable<XRSpace> | XRSpace[], baseSpace: XRSpace, transforms: Float32Array): boolean;
  fillJointRadii?(jointSpaces: Iterable<XRJointSpace> | XRJointSpace[], radii: Float32Array): boolean;
}
