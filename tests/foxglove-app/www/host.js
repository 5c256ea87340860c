// Foxglove Studio (the open-source @foxglove/studio-base 1.48.0 bundle) with the recording and
// the layout of this repository, nothing stored in the browser.
(async function () {
  const layoutData = await (await fetch("layout.json")).json();
  const layout = {
    id: "formation",
    name: "Formation",
    permission: "CREATOR_WRITE",
    baseline: { data: layoutData, savedAt: undefined },
    working: undefined,
    syncInfo: undefined,
  };
  const layouts = new Map([["formation", layout]]);
  const layoutStorage = {
    async list() { return [...layouts.values()]; },
    async get(_ns, id) { return layouts.get(id); },
    async put(_ns, l) { layouts.set(l.id, l); return l; },
    async delete(_ns, id) { layouts.delete(id); },
    async importLayouts() {},
    async migrateUnnamespacedLayouts() {},
  };
  const values = new Map([["telemetry.telemetryEnabled", false], ["telemetry.crashReportingEnabled", false], ["launchDefault", "web"], ["colorScheme", "dark"]]);
  const appConfiguration = {
    get: (k) => values.get(k),
    set: async (k, v) => { values.set(k, v); },
    addChangeListener() {},
    removeChangeListener() {},
  };
  await self.initI18n();
  const element = React.createElement(self.App, {
    deepLinks: [window.location.href],
    appConfiguration,
    dataSources: [new self.RemoteDataSourceFactory(), new self.McapLocalDataSourceFactory(), new self.FoxgloveWebSocketDataSourceFactory()],
    layoutStorage,
    extensionLoaders: [],
    enableGlobalCss: true,
    enableLaunchPreferenceScreen: false,
  });
  ReactDOM.render(element, document.getElementById("root"));
})().catch((e) => { document.body.innerText = "host failed: " + e; console.error(e); });
